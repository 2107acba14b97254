"""`cwi play` headless, its errors, and the commands' viewer controls and debug drawing, driven
through stand-ins for viser's GUI and mjlab's debug visualizer (no browser, no window)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict
from typing import Any

import numpy as np
import pytest
import torch
from mjlab.utils.lab_api.math import matrix_from_quat
from mjlab.viewer.debug_visualizer import DebugVisualizer

from cwi.cli import main
from cwi.env.commands import (
  HAND_SPHERE_RADIUS,
  LINK_SPHERE_RADIUS,
  RANDOM_CLIP,
  REFERENCE_COLOR,
  ROBOT_COLOR,
  HeadCommand,
  LocomotionCommand,
  UpperReferenceCommand,
)
from cwi.env.mdp import hand_keypoints_b
from cwi.tasks.ids import cwi_task_ids

TASK = "Cwi-Teacher-Oli"


# Stand-ins for viser's GUI and mjlab's debug visualizer.


class FakeHandle:
  """A GUI control: `value`, the slider bounds or dropdown options, and its callbacks."""

  def __init__(self, value: Any, **fields: Any) -> None:
    self.value = value
    self.fields = fields
    self.callbacks: list[Callable[[object], None]] = []

  def on_update(self, fn: Callable[[object], None]) -> Callable[[object], None]:
    self.callbacks.append(fn)
    return fn

  on_click = on_update

  def set(self, value: Any) -> None:
    """What a user's input does: a new value, then the callbacks (viser's order)."""
    self.value = value
    for fn in self.callbacks:
      fn(None)


class FakeGui:
  def __init__(self) -> None:
    self.handles: dict[str, FakeHandle] = {}
    self._folder = ""

  @contextmanager
  def add_folder(self, label: str) -> Iterator[None]:
    self._folder = label
    yield

  def add_checkbox(self, label: str, initial_value: bool) -> FakeHandle:
    return self._add(label, initial_value)

  def add_slider(
    self, label: str, min: float, max: float, step: float, initial_value: float
  ) -> FakeHandle:
    assert min <= initial_value <= max and step > 0
    return self._add(label, initial_value, min=min, max=max)

  def add_dropdown(self, label: str, options: tuple[str, ...], initial_value: str) -> FakeHandle:
    assert initial_value in options
    return self._add(label, initial_value, options=tuple(options))

  def add_button(self, label: str) -> FakeHandle:
    return self._add(label, False)

  def _add(self, label: str, value: Any, **fields: Any) -> FakeHandle:
    handle = FakeHandle(value, **fields)
    self.handles[f"{self._folder}/{label}"] = handle
    return handle


class FakeServer:
  def __init__(self) -> None:
    self.gui = FakeGui()


class FakeVisualizer:
  """Collects add_sphere / add_arrow calls; env selection as mjlab's visualizers do it."""

  get_env_indices = DebugVisualizer.get_env_indices

  def __init__(self, env_idx: int, show_all_envs: bool = False) -> None:
    self.env_idx = env_idx
    self.show_all_envs = show_all_envs
    self.spheres: list[tuple[np.ndarray, float, tuple[float, ...]]] = []
    self.arrows: list[tuple[np.ndarray, np.ndarray, tuple[float, ...]]] = []

  def add_sphere(self, center, radius, color, label=None) -> None:
    self.spheres.append((np.asarray(center), radius, color))

  def add_arrow(self, start, end, color, width=0.015, label=None) -> None:
    self.arrows.append((np.asarray(start), np.asarray(end), color))

  def centers(self, radius: float, color: tuple[float, ...]) -> np.ndarray:
    return np.array([c for c, r, col in self.spheres if r == radius and col == color])


# Fixtures.


@pytest.fixture(scope="module")
def gui_env(oli_dataset, exact_cfg):
  """Two exact Oli teacher envs without terminations, so that no reset redraws what a test set."""
  from cwi.env.grouped import CwiRlEnv

  cfg = exact_cfg("oli", "teacher", oli_dataset, 2)
  cfg.terminations = {}
  env = CwiRlEnv(cfg, device="cpu")
  env.reset()  # Draws the commands (as the viewers' first reset does).
  yield env
  env.close()


@pytest.fixture
def terms(gui_env) -> Iterator[tuple[LocomotionCommand, HeadCommand, UpperReferenceCommand]]:
  manager = gui_env.command_manager
  loco, head, upper = (manager.get_term(n) for n in ("loco", "head", "upper"))
  yield loco, head, upper
  # Back to training behaviour for the next test.
  loco.manual = head.manual = None
  upper.clip_controls = None


def _step(env, steps: int = 1) -> None:
  for _ in range(steps):
    env.step(torch.zeros(env.num_envs, env.action_manager.total_action_dim))


# Viewer controls.


def test_locomotion_sliders_drive_the_selected_env(gui_env, terms) -> None:
  loco = terms[0]
  server = FakeServer()
  loco.create_gui("loco", server, lambda: 1)
  h = server.gui.handles
  r = loco.spec.command_ranges
  for label, field in [
    ("v_x", "lin_vel_x"),
    ("v_y", "lin_vel_y"),
    ("yaw rate", "ang_vel_z"),
    ("base height", "base_height"),
  ]:
    assert (h[f"Loco/{label}"].fields["min"], h[f"Loco/{label}"].fields["max"]) == getattr(r, field)

  sampled = loco.goal.clone()
  _step(gui_env)
  assert torch.equal(loco.goal, sampled)  # Not enabled: the sampled goals stay.

  h["Loco/Enable"].set(True)
  for label, value in [("v_x", 0.6), ("v_y", -0.2), ("yaw rate", 0.5), ("base height", 0.7)]:
    h[f"Loco/{label}"].set(value)
  _step(gui_env)
  assert torch.allclose(loco.goal[1], torch.tensor([0.6, -0.2, 0.5, 0.7]))
  assert not loco.zero_velocity[1]
  assert torch.equal(loco.goal[0], sampled[0])

  # A velocity slider a float step off zero still means "stand / squat".
  for label, value in [("v_x", 1e-4), ("v_y", 0.0), ("yaw rate", 0.0)]:
    h[f"Loco/{label}"].set(value)
  _step(gui_env)
  assert loco.zero_velocity[1]
  assert torch.equal(loco.goal[1, :3], torch.zeros(3))


def test_manual_goal_and_head_targets_are_clamped(terms) -> None:
  loco, head, _ = terms
  loco.set_manual_goal(0, [5.0, -5.0, 0.0, 0.0])
  r = loco.spec.command_ranges
  expected = [r.lin_vel_x[1], r.lin_vel_y[0], 0.0, r.base_height[0]]
  assert torch.allclose(loco.goal[0], torch.tensor(expected))
  assert not loco.zero_velocity[0]
  head.set_manual_target(1, [10.0, -10.0])
  assert torch.allclose(head.target[1], torch.stack([head.high[0], head.low[1]]))


def test_head_sliders_drive_the_selected_env(gui_env, terms) -> None:
  head = terms[1]
  server = FakeServer()
  head.create_gui("head", server, lambda: 0)
  h = server.gui.handles
  sliders = [h["Head/head_yaw_joint"], h["Head/head_pitch_joint"]]
  for s, lo, hi in zip(sliders, head.low.tolist(), head.high.tolist(), strict=True):
    assert (s.fields["min"], s.fields["max"]) == (lo, hi)
  other = head.target[1].clone()
  h["Head/Enable"].set(True)
  values = (0.25 * head.low + 0.75 * head.high).tolist()
  for s, v in zip(sliders, values, strict=True):
    s.set(v)
  _step(gui_env)
  assert torch.allclose(head.target[0], torch.tensor(values))
  assert torch.equal(head.target[1], other)


def test_clip_dropdown_hold_and_restart(gui_env, terms) -> None:
  upper = terms[2]
  ref = upper.reference
  server = FakeServer()
  upper.create_gui("upper", server, lambda: 1)
  h = server.gui.handles
  assert h["Upper/Clip"].fields["options"] == (RANDOM_CLIP, *ref.clip_names)
  clip = len(ref.clip_names) - 1
  start, end = int(ref.clip_offsets[clip]), int(ref.clip_offsets[clip + 1])
  assert end - start > 3

  other = upper.frame[0].clone()
  h["Upper/Clip"].set(ref.clip_names[clip])
  _step(gui_env)
  assert int(upper.frame[1]) == start
  assert torch.equal(upper.ref["joint_pos"][1], ref.frames(upper.frame[1:2])["joint_pos"][0])
  nxt, ended = ref.advance(other)
  if not ended:  # The other env plays on as in training.
    assert torch.equal(upper.frame[0], nxt)
  _step(gui_env)
  assert int(upper.frame[1]) == start + 1

  h["Upper/Hold frame"].set(True)
  _step(gui_env, 2)
  assert int(upper.frame[1]) == start + 1
  h["Upper/Restart clip"].set(True)
  _step(gui_env)
  assert int(upper.frame[1]) == start
  h["Upper/Hold frame"].set(False)

  # At its end the chosen clip starts over (instead of a random redraw).
  upper.frame[1] = end - 1
  _step(gui_env)
  assert int(upper.frame[1]) == start

  h["Upper/Clip"].set(RANDOM_CLIP)
  assert upper.clip_controls is not None and upper.clip_controls.clip is None
  _step(gui_env)
  assert int(upper.frame[1]) == start + 1


# Debug drawing.


def test_upper_debug_vis_places_reference_and_robot_hands(gui_env, terms) -> None:
  upper = terms[2]
  robot = gui_env.scene["robot"]
  vis = FakeVisualizer(env_idx=1)
  upper._debug_vis_impl(vis)

  pos = robot.data.root_link_pos_w[1].numpy()
  rot = matrix_from_quat(robot.data.root_link_quat_w[1]).numpy()
  ref_hands = upper.ref["hand_keypoints"][1].reshape(-1, 3).numpy()
  np.testing.assert_allclose(
    vis.centers(HAND_SPHERE_RADIUS, REFERENCE_COLOR), pos + ref_hands @ rot.T, atol=1e-5
  )
  ref_links = upper.ref["body_pos"][1].numpy()
  np.testing.assert_allclose(
    vis.centers(LINK_SPHERE_RADIUS, REFERENCE_COLOR), pos + ref_links @ rot.T, atol=1e-5
  )
  sites, _ = robot.find_sites(upper.reference.hand_sites, preserve_order=True)
  actual_b = hand_keypoints_b(robot, sites, upper.reference.hand_keypoint_offsets)[1]
  np.testing.assert_allclose(
    vis.centers(HAND_SPHERE_RADIUS, ROBOT_COLOR),
    pos + actual_b.reshape(-1, 3).numpy() @ rot.T,
    atol=1e-5,
  )
  assert REFERENCE_COLOR != ROBOT_COLOR
  assert len(vis.spheres) == 6 + ref_links.shape[0] + 6

  everyone, nobody = FakeVisualizer(0, show_all_envs=True), FakeVisualizer(env_idx=5)
  upper._debug_vis_impl(everyone)
  upper._debug_vis_impl(nobody)
  assert len(everyone.spheres) == 2 * len(vis.spheres) and not nobody.spheres


def test_locomotion_debug_vis_arrows_and_height_marker(gui_env, terms) -> None:
  loco = terms[0]
  loco.set_manual_goal(0, [0.8, 0.2, 0.0, 0.6])
  robot = gui_env.scene["robot"]
  vis = FakeVisualizer(env_idx=0)
  loco._debug_vis_impl(vis)
  assert len(vis.arrows) == 2 and len(vis.spheres) == 1
  (c_start, c_end, c_color), (a_start, a_end, a_color) = vis.arrows
  assert c_color == REFERENCE_COLOR and a_color == ROBOT_COLOR
  h = float(robot.data.heading_w[0])
  cmd_w = np.array([np.cos(h) * 0.8 - np.sin(h) * 0.2, np.sin(h) * 0.8 + np.cos(h) * 0.2, 0.0])
  np.testing.assert_allclose((c_end - c_start) / 0.5, cmd_w, atol=1e-5)
  vel = robot.data.root_link_lin_vel_w[0].numpy()
  np.testing.assert_allclose((a_end - a_start) / 0.5, [vel[0], vel[1], 0.0], atol=1e-5)
  marker = vis.spheres[0][0]
  base = robot.data.root_link_pos_w[0].numpy()
  np.testing.assert_allclose(marker[:2], base[:2], atol=1e-6)
  assert marker[2] == pytest.approx(float(gui_env.scene.env_origins[0, 2]) + 0.6, abs=1e-6)


# The command.


def test_play_headless_random_prints_a_summary(oli_dataset, capsys) -> None:
  args = ["--agent", "random", "--viewer", "none", "--steps", "20", "--num-envs", "2"]
  code = main(["play", TASK, *args, "--device", "cpu", "--dataset", str(oli_dataset)])
  out = capsys.readouterr().out
  assert code == 0
  lines = [line for line in out.splitlines() if line.startswith("t=")]
  # 20 steps at 50 Hz: no full second, one line for the 0.4 s run.
  assert len(lines) == 1, out
  assert "0.40 s" in lines[0] and "reward/step" in lines[0] and "K_u error" in lines[0]


def test_play_from_a_checkpoint(gui_env, oli_dataset, tmp_path, capsys) -> None:
  from mjlab.rl import MjlabOnPolicyRunner, RslRlVecEnvWrapper
  from mjlab.tasks.registry import load_rl_cfg

  # An untrained policy of the task's shape, saved as training would.
  path = tmp_path / "model_0.pt"
  runner = MjlabOnPolicyRunner(RslRlVecEnvWrapper(gui_env), asdict(load_rl_cfg(TASK)), device="cpu")
  runner.save(str(path))
  args = ["--checkpoint", str(path), "--viewer", "none", "--steps", "3", "--num-envs", "1"]
  assert main(["play", TASK, *args, "--device", "cpu", "--dataset", str(oli_dataset)]) == 0
  out = capsys.readouterr().out
  assert "model_0.pt" in out and sum(line.startswith("t=") for line in out.splitlines()) == 1


def test_unknown_task_lists_the_cwi_tasks(capsys) -> None:
  assert main(["play", "Cwi-Teacher-Atlas", "--viewer", "none"]) == 2
  err = capsys.readouterr().err
  assert "unknown CWI task 'Cwi-Teacher-Atlas'" in err
  assert all(t in err for t in cwi_task_ids())
  assert "Traceback" not in err


def test_missing_checkpoint_names_the_file(tmp_path, capsys) -> None:
  missing = tmp_path / "nowhere" / "model_100.pt"
  assert main(["play", TASK, "--checkpoint", str(missing), "--viewer", "none"]) == 2
  assert str(missing) in capsys.readouterr().err


def test_agent_and_checkpoint_exclude_each_other(tmp_path, capsys) -> None:
  path = tmp_path / "model.pt"
  path.touch()
  assert main(["play", TASK, "--agent", "zero", "--checkpoint", str(path)]) == 2
  assert "either --agent or --checkpoint" in capsys.readouterr().err
