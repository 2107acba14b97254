"""The `amp` observation group on the teacher env (synthetic Oli dataset, 4 envs, CPU): the window
holds `lower_body_state` frames of the robot, shifts one frame per step, ignores the upper body,
and matches the expert windows of M_l in size and scale."""

from __future__ import annotations

import math

import pytest
import torch
from mjlab.envs import ManagerBasedRlEnv
from mjlab.utils.lab_api.math import matrix_from_quat

from cwi.datasets.lower import AMP_WINDOW, LowerLayout
from cwi.env.amp import AMP_GROUP, AMP_TERM, AmpWindow
from cwi.env.commands import UPPER_COMMAND
from cwi.env.data import ExpertWindows
from cwi.features import LOWER_STATE_FEATURES, lower_body_state, stack_features
from cwi.robots import get_robot

NUM_ENVS = 4
STEPS = 10
FEATURE_DIM = 82
"""Oli: 2 + 1 + 1 + 12 + 12 joints + 6 links x (3 + 6)."""


@pytest.fixture(scope="module")
def dataset(oli_dataset):
  return oli_dataset


@pytest.fixture(scope="module")
def env(oli_teacher_env):
  return oli_teacher_env


def _term(env: ManagerBasedRlEnv) -> AmpWindow:
  return env.observation_manager.get_term_cfg(AMP_GROUP, AMP_TERM).func


def _start_history(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, AMP_WINDOW - 1, D) the M_l frames before each env's start frame (the reset writer's)."""
  return env.command_manager.get_term(UPPER_COMMAND).writer.amp_history


def _expected_frame(env: ManagerBasedRlEnv) -> torch.Tensor:
  # Independent of the term: names resolved here, straight from the robot's data.
  layout = LowerLayout.from_spec(get_robot("oli"))
  robot = env.scene["robot"]
  joints = [robot.joint_names.index(name) for name in layout.joints]
  bodies = [robot.body_names.index(name) for name in layout.key_bodies]
  data, origins = robot.data, env.scene.env_origins
  state = lower_body_state(
    data.root_link_pos_w - origins,
    matrix_from_quat(data.root_link_quat_w),
    data.root_link_lin_vel_w,
    data.root_link_ang_vel_w,
    data.joint_pos[:, joints],
    data.joint_vel[:, joints],
    data.body_link_pos_w[:, bodies] - origins[:, None],
    matrix_from_quat(data.body_link_quat_w[:, bodies]),
  )
  return stack_features(state)


def _base_height_index() -> int:
  shapes = LowerLayout.from_spec(get_robot("oli")).feature_shapes()
  offset = 0
  for name in LOWER_STATE_FEATURES:
    if name == "base_height":
      return offset
    offset += math.prod(shapes[name])
  raise AssertionError("no base_height feature")


def test_amp_window_rollout(env: ManagerBasedRlEnv) -> None:
  torch.manual_seed(0)
  n, d = NUM_ENVS, FEATURE_DIM
  obs, _ = env.reset()
  assert obs[AMP_GROUP].shape == (n, AMP_WINDOW * d)
  # Right after a reset the window is the expert frames that led to the start state, then the
  # current frame.
  window = obs[AMP_GROUP].reshape(n, AMP_WINDOW, d)
  assert torch.allclose(window[:, -1], _expected_frame(env))
  assert torch.equal(window[:, :-1], _start_history(env))
  previous = window.clone()
  for _ in range(STEPS):
    action = torch.rand(n, env.action_manager.total_action_dim) * 2.0 - 1.0
    obs, _, terminated, time_out, _ = env.step(action)
    amp = obs[AMP_GROUP]
    assert amp.shape == (n, AMP_WINDOW * d) and torch.isfinite(amp).all()
    window = amp.reshape(n, AMP_WINDOW, d)
    current = _expected_frame(env)
    assert torch.allclose(window[:, -1], current, atol=1e-6)
    running = ~(terminated | time_out)
    # Oldest first: frame k now is frame k + 1 one step ago.
    assert torch.equal(window[running, :-1], previous[running, 1:])
    # Envs reset in this step restart from the expert frames before their start frame.
    reset = ~running
    assert torch.equal(window[reset, :-1], _start_history(env)[reset])
    previous = window.clone()
  # A second evaluation within the same step does not shift the window again.
  again = _term(env)(env)
  assert torch.equal(again.reshape(n, AMP_WINDOW, d), previous)


def test_upper_body_does_not_enter_the_amp_frame(env: ManagerBasedRlEnv) -> None:
  env.reset()
  for _ in range(3):
    env.step(torch.rand(NUM_ENVS, env.action_manager.total_action_dim) * 2.0 - 1.0)
  term = _term(env)
  before = term.current_frame().clone()
  robot = env.scene["robot"]
  upper = get_robot("oli").upper_joints
  joint_ids = torch.tensor([robot.joint_names.index(name) for name in upper])
  q = robot.data.joint_pos[:, joint_ids] + 0.3 * (torch.rand(NUM_ENVS, len(upper)) - 0.5)
  qd = torch.randn(NUM_ENVS, len(upper))
  robot.write_joint_state_to_sim(q, qd, joint_ids=joint_ids)
  env.sim.forward()
  # The write reached the sim (the test would pass vacuously otherwise).
  assert torch.allclose(robot.data.joint_pos[:, joint_ids], q, atol=1e-6)
  after = term.current_frame()
  assert torch.allclose(after, before, atol=1e-6)
  env.reset()


def test_expert_windows_match_the_policy_side(env: ManagerBasedRlEnv, dataset) -> None:
  expert = ExpertWindows(dataset / "lower" / "walk")
  assert expert.feature_dim == FEATURE_DIM == _term(env).feature_dim
  assert expert.window == AMP_WINDOW
  batch = expert.sample(64, generator=torch.Generator().manual_seed(0))
  assert batch.shape == (64, AMP_WINDOW, FEATURE_DIM)
  # Same features in the same units: the base height lies in one plausible range on both sides.
  h = _base_height_index()
  obs, _ = env.reset()
  policy = obs[AMP_GROUP].reshape(NUM_ENVS, AMP_WINDOW, FEATURE_DIM)
  for side in (batch[..., h], policy[..., h]):
    assert ((side > 0.2) & (side < 1.1)).all()


def test_partial_reset_fills_only_the_reset_envs(env: ManagerBasedRlEnv) -> None:
  # The reset path re-evaluates every env; the running ones must keep their window unshifted.
  n, d = NUM_ENVS, FEATURE_DIM
  env.reset()
  for _ in range(3):
    obs, _, _, _, _ = env.step(torch.rand(n, env.action_manager.total_action_dim) * 2.0 - 1.0)
  before = obs[AMP_GROUP].reshape(n, AMP_WINDOW, d).clone()
  obs, _ = env.reset(env_ids=torch.tensor([0]))
  window = obs[AMP_GROUP].reshape(n, AMP_WINDOW, d)
  assert torch.equal(window[1:], before[1:])
  assert torch.equal(window[0, :-1], _start_history(env)[0])
  assert torch.allclose(window[0, -1], _expected_frame(env)[0])
  env.reset()


def test_terminal_windows_survive_the_auto_reset(env: ManagerBasedRlEnv) -> None:
  # Every env "falls" on the next step; the post-reset observation starts new windows, and the
  # windows the episodes ended with come in extras.
  from cwi.env.grouped import AMP_TERMINAL, AMP_TERMINAL_IDS

  n, d = NUM_ENVS, FEATURE_DIM
  fall = env.termination_manager.get_term_cfg("fall")
  height = fall.params["minimum_height"]
  obs, _ = env.reset()
  obs, *_ = env.step(torch.zeros(n, env.action_manager.total_action_dim))
  before = obs[AMP_GROUP].reshape(n, AMP_WINDOW, d).clone()
  fall.params["minimum_height"] = 10.0
  try:
    obs, _, terminated, _, extras = env.step(torch.zeros(n, env.action_manager.total_action_dim))
  finally:
    fall.params["minimum_height"] = height
  assert terminated.all()
  assert torch.equal(extras[AMP_TERMINAL_IDS], torch.arange(n))
  terminal = extras[AMP_TERMINAL].reshape(n, AMP_WINDOW, d)
  assert torch.equal(terminal[:, :-1], before[:, 1:])
  # The new episodes' windows are not the terminal ones.
  assert not torch.allclose(obs[AMP_GROUP].reshape(n, AMP_WINDOW, d), terminal)
  # A step without resets carries none.
  _, _, terminated, _, extras = env.step(torch.zeros(n, env.action_manager.total_action_dim))
  assert (AMP_TERMINAL in extras) == bool(terminated.any())
  env.reset()
