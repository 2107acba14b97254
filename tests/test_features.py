"""AMP lower-body state: a hand-computed case, heading invariance, one definition for both sides."""

import inspect
import math

import torch
from scipy.spatial.transform import Rotation

from cwi.datasets.lower import LOWER_FEATURES
from cwi.features import LOWER_STATE_FEATURES, lower_body_state, stack_features


def _frames(n: int = 5, k: int = 6, j: int = 12, seed: int = 0):
  g = torch.Generator().manual_seed(seed)
  rot = torch.tensor(Rotation.random(n * (k + 1), random_state=seed).as_matrix())
  return (
    torch.randn(n, 3, generator=g, dtype=torch.float64),
    rot[:n],
    torch.randn(n, 3, generator=g, dtype=torch.float64),
    torch.randn(n, 3, generator=g, dtype=torch.float64),
    torch.randn(n, j, generator=g, dtype=torch.float64),
    torch.randn(n, j, generator=g, dtype=torch.float64),
    torch.randn(n, k, 3, generator=g, dtype=torch.float64),
    rot[n:].reshape(n, k, 3, 3),
  )


def test_hand_computed_frame() -> None:
  # Base at (1, 2, 0.8) turned 90 deg left, moving along world +y at 0.5 m/s: forward in heading.
  yaw = torch.tensor(Rotation.from_euler("z", 90, degrees=True).as_matrix())[None]
  link = torch.tensor([[[1.0, 2.1, 0.3]]], dtype=torch.float64)
  state = lower_body_state(
    torch.tensor([[1.0, 2.0, 0.8]], dtype=torch.float64),
    yaw,
    torch.tensor([[0.0, 0.5, 0.0]], dtype=torch.float64),
    torch.tensor([[0.0, 0.0, 0.7]], dtype=torch.float64),
    torch.zeros(1, 12, dtype=torch.float64),
    torch.zeros(1, 12, dtype=torch.float64),
    link,
    yaw[:, None],
  )
  assert torch.allclose(state["base_lin_vel"], torch.tensor([[0.5, 0.0]], dtype=torch.float64))
  assert math.isclose(state["yaw_rate"].item(), 0.7) and math.isclose(
    state["base_height"].item(), 0.8
  )
  # World +y is the heading's forward (+x): the link 0.1 m along world +y is 0.1 m ahead.
  assert torch.allclose(state["body_pos"], torch.tensor([[[0.1, 0.0, -0.5]]], dtype=torch.float64))
  assert torch.allclose(
    state["body_rot6d"], torch.tensor([[[1.0, 0, 0, 0, 1.0, 0]]], dtype=torch.float64)
  )


def test_invariant_to_heading_and_ground_position() -> None:
  frames = _frames()
  turn = torch.tensor(Rotation.from_euler("z", 2.1).as_matrix())
  shift = torch.tensor([3.0, -4.0, 0.0], dtype=torch.float64)
  moved = (
    frames[0] @ turn.T + shift,
    turn @ frames[1],
    frames[2] @ turn.T,
    frames[3] @ turn.T,
    frames[4],
    frames[5],
    frames[6] @ turn.T + shift,
    turn @ frames[7],
  )
  a, b = stack_features(lower_body_state(*frames)), stack_features(lower_body_state(*moved))
  assert torch.allclose(a, b, atol=1e-12)
  assert a.shape == (5, 2 + 1 + 1 + 12 + 12 + 6 * 3 + 6 * 6)


def test_one_definition_and_no_upper_body_input() -> None:
  assert LOWER_FEATURES is LOWER_STATE_FEATURES
  params = inspect.signature(lower_body_state).parameters
  assert not any("upper" in p or "arm" in p or "hand" in p for p in params)
