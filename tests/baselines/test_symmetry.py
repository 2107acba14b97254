"""The left/right mirror maps (`cwi.baselines.symmetry`) of Oli and G1: involutions, the nominal
pose is its own image, signs follow the joint names, and forward kinematics commutes with the
mirror (a left arm raised is the right arm raised), for links, hand frames, hand keypoints and the
teacher's upper reference."""

from __future__ import annotations

import pytest
import torch

from cwi.baselines.symmetry import TaskMirror, keypoints, mirror_name, robot_mirror
from cwi.datasets.upper import UpperLayout
from cwi.env.random_reference import RandomUpperTargets
from cwi.robots.spec import SIDES, UPPER_KEY_ROLES

ROBOTS = ("oli", "g1")


def _task_mirror(robot: str) -> TaskMirror:
  spec = robot_mirror(robot).spec
  layout = UpperLayout.from_spec(spec)
  k = len(UPPER_KEY_ROLES)
  key_offsets = torch.as_tensor(layout.key_offsets, dtype=torch.float32).expand(k, 3, 3)
  hand_offsets = torch.as_tensor(layout.hand_offsets, dtype=torch.float32)
  return TaskMirror(robot, spec.lower_joints, key_offsets, hand_offsets)


def _fk(robot: str, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
  """Base-frame poses of all bodies for q (n, policy joints) (the root is the base here)."""
  mirror = robot_mirror(robot)
  kin = mirror.kinematics
  cols = [kin.joint_names.index(j) for j in mirror.spec.joint_names]
  full = torch.zeros(len(q), kin.num_joints)
  full[:, cols] = q
  return kin.forward(torch.zeros(len(q), 3), torch.eye(3).expand(len(q), 3, 3), full)


def _raised_left_arm(robot: str) -> torch.Tensor:
  names = robot_mirror(robot).spec.joint_names
  q = torch.zeros(1, len(names))
  for joint, angle in (
    ("left_shoulder_pitch_joint", -1.2),
    ("left_shoulder_roll_joint", 0.8),  # away from the body on both robots
    ("left_elbow_joint", 0.3),
    ("waist_yaw_joint", 0.2),
  ):
    q[0, names.index(joint)] = angle
  return q


@pytest.mark.parametrize("robot", ROBOTS)
def test_joint_mirror_is_an_involution_that_keeps_the_nominal_pose(robot: str) -> None:
  mirror = robot_mirror(robot)
  joints = mirror.joints()
  q = torch.randn(7, len(joints.names))
  assert torch.equal(joints(joints(q)), q)
  q0 = torch.tensor([mirror.spec.nominal_pose()[j] for j in joints.names])
  torch.testing.assert_close(joints(q0), q0)


@pytest.mark.parametrize("robot", ROBOTS)
def test_signs_from_the_axes_follow_the_joint_names(robot: str) -> None:
  joints = robot_mirror(robot).joints()
  for name, partner, sign in zip(joints.names, joints.perm, joints.sign, strict=True):
    assert joints.names[partner] == mirror_name(name)
    assert sign == (-1.0 if ("_roll" in name or "_yaw" in name) else 1.0), name


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_raised_left_arm_mirrors_to_the_raised_right_arm_by_fk(robot: str) -> None:
  mirror = robot_mirror(robot)
  names = mirror.spec.joint_names
  q = _raised_left_arm(robot)
  q_mirror = mirror.joints()(q)
  assert q_mirror[0, names.index("left_shoulder_pitch_joint")] == 0.0
  assert q_mirror[0, names.index("right_shoulder_pitch_joint")] == -1.2
  assert q_mirror[0, names.index("right_shoulder_roll_joint")] == -0.8

  bodies = [mirror.spec.upper_key_bodies[r] for r in UPPER_KEY_ROLES]
  ids = [mirror.kinematics.body_index(b) for b in bodies]
  pos, rot = _fk(robot, q)
  pos_m, rot_m = _fk(robot, q_mirror)
  mirrored_pos, mirrored_rot = mirror.frames(bodies)(pos[:, ids], rot[:, ids])
  torch.testing.assert_close(mirrored_pos, pos_m[:, ids], atol=1e-4, rtol=0)
  torch.testing.assert_close(mirrored_rot, rot_m[:, ids], atol=1e-4, rtol=0)
  # The raised hand is now the right one: as high, on the other side.
  hand = {side: bodies.index(mirror.spec.upper_key_bodies[f"{side}_hand"]) for side in SIDES}
  left, right = pos[0, ids[hand["left"]]], pos_m[0, ids[hand["right"]]]
  torch.testing.assert_close(right, left * torch.tensor([1.0, -1.0, 1.0]), atol=1e-4, rtol=0)


@pytest.mark.parametrize("robot", ROBOTS)
def test_hand_keypoints_mirror_by_fk(robot: str) -> None:
  mirror = robot_mirror(robot)
  task = _task_mirror(robot)
  layout = UpperLayout.from_spec(mirror.spec)
  ids = [mirror.kinematics.body_index(b) for b in layout.hand_bodies]
  site_pos = torch.as_tensor(layout.site_pos, dtype=torch.float32)
  site_rot = torch.as_tensor(layout.site_rot, dtype=torch.float32)

  def hand_points(q: torch.Tensor) -> torch.Tensor:
    pos, rot = _fk(robot, q)
    origin = pos[:, ids] + torch.einsum("nhij,hj->nhi", rot[:, ids], site_pos)
    return keypoints(origin, rot[:, ids] @ site_rot, task.hand_offsets).reshape(len(q), 18)

  q = _raised_left_arm(robot)
  points = hand_points(q)
  mirrored = task.hand_keypoints(points)
  torch.testing.assert_close(mirrored, hand_points(mirror.joints()(q)), atol=1e-4, rtol=0)
  torch.testing.assert_close(task.hand_keypoints(mirrored), points, atol=1e-4, rtol=0)


@pytest.mark.parametrize("robot", ROBOTS)
def test_upper_reference_mirrors_to_the_reference_of_the_mirrored_targets(robot: str) -> None:
  """The teacher's m_u of random joint targets (their FK), mirrored, is m_u of the mirrored
  targets: joints, link poses, 6-D orientations, keypoints and hand keypoints together."""
  mirror = robot_mirror(robot)
  spec = mirror.spec
  task = _task_mirror(robot)
  lower = torch.tensor([spec.joint(j).lower for j in spec.upper_joints])
  upper = torch.tensor([spec.joint(j).upper for j in spec.upper_joints])
  # Limits mirrored into themselves, so a target and its mirror image are both in range.
  bound = torch.minimum(upper.abs(), lower.abs()).clamp(max=1.0)
  limits = torch.stack([-bound, bound], dim=-1)
  targets = RandomUpperTargets(robot, limits, 0.02, 3, torch.device("cpu"))

  def reference() -> torch.Tensor:
    ref = targets.frames()
    n = len(ref["joint_pos"])
    fields = ("joint_pos", "body_pos", "body_rot6d", "body_keypoints", "hand_keypoints")
    return torch.cat([ref[f].reshape(n, -1) for f in fields], dim=-1)

  original = reference()
  upper_mirror = mirror.joints(spec.upper_joints)
  targets.previous, targets.next = upper_mirror(targets.previous), upper_mirror(targets.next)
  torch.testing.assert_close(task.upper_reference(original), reference(), atol=1e-4, rtol=0)
