"""Ground contact in retargeting: stance switches are continuous, and no part of a foot's collision
geometry goes below the ground (its true lowest point, not the sole rectangle)."""

from dataclasses import replace

import numpy as np
import pytest

from cwi.motion.human import SIDES
from cwi.motion.load import load_human_motion
from cwi.retarget.pipeline import RetargetPipeline
from cwi.retarget.robot_points import KEY_POINT_ROLES
from cwi.retarget.targets import build_targets

from ..conftest import shared_path
from .robot_motion import human_from_robot

FPS = 50.0


@pytest.fixture(scope="module", params=["g1", "oli"])
def pipeline(request) -> RetargetPipeline:
  return RetargetPipeline(request.param, fps=FPS)


def _leg_lift(pipeline: RetargetPipeline, frames: int = 150, lift_rad: float = 0.45):
  """Standing at q0; the left foot is raised (hip and knee flex, the ankle keeps the sole level)
  over 0.6 s, held, and put down again: a stance label switches off and back on."""
  points = pipeline.points
  spec, kin = points.spec, points.kinematics
  nominal = spec.nominal_pose()
  q0 = np.array([nominal.get(j, 0.0) for j in kin.joint_names])
  t = np.arange(frames) / FPS
  bump = np.clip(np.minimum(t - 0.4, 2.4 - t) / 0.6, 0.0, 1.0)
  bump = bump * bump * (3 - 2 * bump)
  q = np.tile(q0, (frames, 1))
  for role, gain in (("hip_pitch", -1.0), ("knee", 2.0), ("ankle_pitch", -1.0)):
    joint = next(i for i, n in enumerate(kin.joint_names) if n.startswith("left") and role in n)
    q[:, joint] += gain * lift_rad * bump
  root_pos = np.tile([0.0, 0.0, spec.standing_base_height], (frames, 1))
  root_rot = np.tile(np.eye(3), (frames, 1, 1))
  return human_from_robot(points, root_pos, root_rot, q, fps=FPS)


def _with_raised_left_ankle(human, offset: float):
  """The capture's left ankle (and toe) markers sit `offset` higher than the right ones."""
  positions = human.positions.copy()
  for name in ("left_ankle", "left_toe"):
    positions[:, human.index(name), 2] += offset
  return replace(human, positions=positions)


def test_ankle_target_does_not_jump_at_a_stance_switch(pipeline) -> None:
  """A stance label switching off and on again, on a foot whose capture stands 3 cm higher than
  the other: the ankle target moves no faster than the capture's ankle (plus the slow ground
  shift), where putting only the stance frames at the stance height jumped by centimetres."""
  human = _with_raised_left_ankle(_leg_lift(pipeline), 0.03)
  targets = build_targets(human, pipeline.points)
  left = targets.contact[:, 0]
  assert left[0] and left[-1] and not left.all(), "the lift must switch the left stance label"
  assert targets.contact[:, 1].all()
  ankle = KEY_POINT_ROLES.index(f"{SIDES[0]}_ankle")
  z = targets.points[:, ankle, 2]
  stance_height = pipeline.points.rest_sole_height(0)
  np.testing.assert_allclose(z[left], stance_height)
  # The human ankle as the targets scale and shift it (every scale is 1 for this robot-made
  # capture); the per-foot correction is constant in stance and between stances here.
  assert targets.scales["leg"] == pytest.approx(1.0)
  human_z = human.positions[:, human.index("left_ankle"), 2] + targets.ground_shift_m
  assert human_z[left].max() - stance_height > 0.01  # the capture's offset the targets remove
  allowed = np.abs(np.diff(human_z)).max()
  assert np.abs(np.diff(z)).max() <= allowed + 1e-3, (np.abs(np.diff(z)).max(), allowed)


def test_lifted_foot_solves_without_an_acceleration_spike(pipeline) -> None:
  """The solved legs follow the lift without a spike at the switches: measured 38 rad/s^2 (G1)
  and 30 (Oli) at most, where the stepped ankle target gave 60 and 61 (the source's knee peaks at
  6 * 0.9 rad / (0.6 s)^2 = 15)."""
  human = _with_raised_left_ankle(_leg_lift(pipeline), 0.03)
  clip = pipeline.retarget(human)
  acc = np.abs(np.diff(clip.joint_pos, n=2, axis=0)) * FPS**2
  assert acc.max() < 50.0, acc.max()


def test_lowest_point_jacobian_matches_finite_differences(pipeline) -> None:
  solver = pipeline.solver
  rng = np.random.default_rng(0)
  q = np.clip(solver.q0 + rng.normal(0, 0.3, solver.nq), solver.lower, solver.upper)[None]
  tilt = np.array([[[np.cos(0.4), 0, np.sin(0.4)], [0, 1, 0], [-np.sin(0.4), 0, np.cos(0.4)]]])
  root = np.array([[0.0, 0.0, 0.8]])
  _, _, points, axes, anchors = solver._evaluate(root, tilt, q)
  jac = solver._point_jacobian(points, root, axes, anchors)[0, solver.lowest_index, 2]
  eps = 1e-6
  for j in rng.choice(solver.nq, 8, replace=False):
    dq = np.zeros_like(q)
    dq[0, j] = eps
    up = solver._evaluate(root, tilt, q + dq)[2][0, solver.lowest_index, 2]
    down = solver._evaluate(root, tilt, q - dq)[2][0, solver.lowest_index, 2]
    np.testing.assert_allclose((up - down) / (2 * eps), jac[:, 6 + j], atol=1e-6)


def test_dance_keeps_the_true_foot_geometry_above_ground(pipeline) -> None:
  """05_02 (dance, first 4 s): G1's capsule feet tilt; the sole rectangle stayed above the ground
  while the capsules went 8.6 mm into it (and the report said 0)."""
  motion = load_human_motion(shared_path("data", "mocap", "cmu_bvh", "05_02.bvh"))
  part = slice(1, 481)  # frame 0 is the T-pose
  motion = replace(motion, positions=motion.positions[part], rotations=motion.rotations[part])
  clip = pipeline.retarget(motion)
  lowest = pipeline.points.lowest_foot_points(clip.body_pos_w, clip.body_rot_w)[..., 2]
  assert lowest.min() >= 0.0, lowest.min()
  assert clip.quality["foot_penetration_mm"] == 0.0
  # ...and the feet are not lifted off the ground to get there: stance soles stay on it.
  assert clip.quality["stance_sole_height_max_mm"] < 10.0
