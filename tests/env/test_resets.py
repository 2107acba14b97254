"""The data reset's root state: the random yaw is mjlab's Rz (`matrix_from_euler`), the same numbers
as the hand-written cos/sin matrix it replaced."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch
from mjlab.utils.lab_api.math import quat_from_matrix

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
