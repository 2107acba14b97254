"""The data reset's root state: the random yaw is mjlab's Rz (`matrix_from_euler`), the same numbers
as the hand-written cos/sin matrix it replaced."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch
from mjlab.utils.lab_api.math import quat_from_matrix

from cwi.env.commands import UPPER_COMMAND
from cwi.env.reference import rot6d_to_matrix_torch
from cwi.env.resets import DataResetCfg, DataResetWriter


def _old_rot_z(yaw: torch.Tensor) -> torch.Tensor:
  """The formula `resets._rot_z` had."""
  c, s = torch.cos(yaw), torch.sin(yaw)
  zero, one = torch.zeros_like(yaw), torch.ones_like(yaw)
  rows = [torch.stack([c, -s, zero], -1), torch.stack([s, c, zero], -1)]
  return torch.stack([*rows, torch.stack([zero, zero, one], -1)], -2)


class _Robot:
  def __init__(self) -> None:
    self.root: torch.Tensor | None = None

  def write_root_state_to_sim(self, root: torch.Tensor, env_ids: torch.Tensor) -> None:
    self.root = root


def _start_state(n: int) -> dict[str, torch.Tensor]:
  g = torch.Generator().manual_seed(1)
  return {
    "base_height": 0.6 + 0.1 * torch.rand(n, generator=g),
    "base_rot6d": torch.randn(n, 6, generator=g),
    "base_lin_vel": torch.randn(n, 3, generator=g),
    "base_ang_vel": torch.randn(n, 3, generator=g),
  }


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.3, math.pi, None])
def test_reset_root_yaw_is_the_old_rot_z(yaw: float | None) -> None:
  """`_write_root` with a fixed yaw (or random ones) and no velocity noise: the pose and velocities
  it writes are those of the old formula, to the bit."""
  n = 6
  yaw_range = (-math.pi, math.pi) if yaw is None else (yaw, yaw)
  cfg = DataResetCfg(yaw_range=yaw_range, base_lin_vel_noise=0.0, base_ang_vel_noise=0.0)
  robot, scene = _Robot(), SimpleNamespace(env_origins=torch.zeros(n, 3))
  writer = object.__new__(DataResetWriter)  # only what `_write_root` reads
  writer.cfg, writer.device = cfg, torch.device("cpu")
  writer.robot, writer.env = robot, SimpleNamespace(scene=scene)  # type: ignore[assignment]
  s = _start_state(n)
  torch.manual_seed(0)
  writer._write_root(torch.arange(n), s)
  torch.manual_seed(0)
  drawn = yaw_range[0] + torch.rand(n) * (yaw_range[1] - yaw_range[0])
  rot = _old_rot_z(drawn)
  expected = torch.cat(
    [
      torch.stack([torch.zeros(n), torch.zeros(n), s["base_height"]], -1),
      quat_from_matrix(rot @ rot6d_to_matrix_torch(s["base_rot6d"])),
      (rot @ s["base_lin_vel"][..., None])[..., 0],
      (rot @ s["base_ang_vel"][..., None])[..., 0],
    ],
    dim=-1,
  )
  assert robot.root is not None and torch.equal(robot.root, expected)


def test_walk_starts_nearest_the_goal_velocity(oli_dataset) -> None:
  from cwi.env.data import library_paths
  from cwi.env.resets import LowerStartFrames

  walk = LowerStartFrames(library_paths(oli_dataset)["walk"], torch.device("cpu"))
  velocity = walk.fields["base_lin_vel"][walk.start_frames, :2]
  goals = torch.stack([velocity.min(0).values, velocity.max(0).values, velocity.mean(0)])
  torch.manual_seed(0)
  # So many candidates that every start frame is drawn: the choice is the nearest of all frames.
  chosen = walk.sample_near(goals, 50 * len(walk.start_frames))
  nearest = (velocity[None] - goals[:, None]).norm(dim=-1).min(dim=-1).values
  got = (walk.fields["base_lin_vel"][chosen, :2] - goals).norm(dim=-1)
  torch.testing.assert_close(got, nearest)
  assert set(chosen.tolist()) <= set(walk.start_frames.tolist())
  # One candidate is one uniform draw, the same as `sample`.
  torch.manual_seed(1)
  one = walk.sample_near(goals, 1)
  torch.manual_seed(1)
  assert torch.equal(one, walk.sample(3))


def test_bad_walk_start_candidates_are_named(oli_dataset, tmp_path) -> None:
  from cwi.scripts.train import run_training, training_env_cfg
  from tests.helpers import small_run

  with pytest.raises(
    ValueError, match=r"DataResetCfg.walk_start_candidates: 0, expected an integer"
  ):
    DataResetWriter(None, "oli", oli_dataset, DataResetCfg(walk_start_candidates=0))  # type: ignore[arg-type]
  for options, expected in (
    (dict(walk_start_candidates=0), "--walk-start-candidates 0: expected an integer >= 1"),
    (
      dict(walk_start_candidates=4, start_state="standing"),
      "--walk-start-candidates picks data starts; --start-state standing has none",
    ),
  ):
    with pytest.raises(ValueError, match=expected):
      run_training(small_run(tmp_path, oli_dataset, **options), log=lambda _: None)
  cfg = training_env_cfg(
    small_run(tmp_path, oli_dataset, start_state="data", walk_start_candidates=8)
  )
  assert cfg.commands[UPPER_COMMAND].reset.walk_start_candidates == 8  # type: ignore[attr-defined]


def test_an_env_s_walk_starts_follow_its_goal(oli_dataset) -> None:
  from cwi.env.commands import LOCO_COMMAND, LocomotionCommand, UpperReferenceCommand, command_term
  from cwi.env.grouped import CwiRlEnv
  from tests.env.conftest import exact_env_cfg

  cfg = exact_env_cfg("oli", "teacher", oli_dataset, 8)
  upper_cfg = cfg.commands[UPPER_COMMAND]
  upper_cfg.reset.walk_start_candidates = 100_000  # type: ignore[attr-defined]
  env = CwiRlEnv(cfg, device="cpu")
  try:
    env.reset()
    writer = command_term(env, UPPER_COMMAND, UpperReferenceCommand).writer
    goal = command_term(env, LOCO_COMMAND, LocomotionCommand).command[:, :2]
    assert writer is not None
    walk = writer.libraries["walk"]
    walking = (writer.start_kind == 0).nonzero().flatten()
    assert len(walking) > 0
    velocity = walk.fields["base_lin_vel"][walk.start_frames, :2]
    nearest = (velocity[None] - goal[walking, None]).norm(dim=-1).min(dim=-1).values
    got = walk.fields["base_lin_vel"][writer.start_frame[walking], :2] - goal[walking]
    torch.testing.assert_close(got.norm(dim=-1), nearest)
  finally:
    env.close()
