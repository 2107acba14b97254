"""A human motion made from a robot's own joint trajectory, for round-trip tests of retargeting."""

from __future__ import annotations

import numpy as np

from cwi.geometry import matrix_to_wxyz
from cwi.motion.human import SIDES, HumanMotion
from cwi.retarget.robot_points import KEY_POINT_ROLES, RobotPoints, hand_rest_frame


def standing_upper_body_trajectory(points: RobotPoints, frames: int, fps: float, seed: int = 0):
  """Legs at q0 (soles flat on the ground), waist and arms on smooth random sinusoids."""
  spec, kin = points.spec, points.kinematics
  rng = np.random.default_rng(seed)
  lower, upper = kin.joint_lower, kin.joint_upper
  nominal = spec.nominal_pose()
  q0 = np.array([nominal.get(j, 0.0) for j in kin.joint_names])
  t = np.arange(frames)[:, None] / fps
  moving = np.array([j in spec.upper_joints for j in kin.joint_names])
  amplitude = np.where(moving, rng.uniform(0.2, 0.5, kin.num_joints), 0.0)
  freq = rng.uniform(0.2, 0.6, kin.num_joints)
  phase = rng.uniform(0, 2 * np.pi, kin.num_joints)
  q = q0 + amplitude * np.sin(2 * np.pi * freq * t + phase)
  margin = 0.1 * (upper - lower)
  q = np.clip(q, lower + margin, upper - margin)
  q[:, ~moving] = q0[~moving]
  root_pos = np.tile([0.0, 0.0, spec.standing_base_height], (frames, 1))
  root_rot = np.tile(np.eye(3), (frames, 1, 1))
  return root_pos, root_rot, q


def human_from_robot(points: RobotPoints, root_pos, root_rot, q, fps: float) -> HumanMotion:
  """Canonical joints placed on the robot's key points (same proportions: every scale is 1)."""
  frames = len(q)

  def place(rp, rr, qq):
    body_pos, body_rot = points.forward(rp, rr, qq)
    key = {
      role: body_pos[:, p.body] + body_rot[:, p.body] @ p.offset
      for role, p in zip(KEY_POINT_ROLES, points.key_points, strict=True)
    }
    for i, side in enumerate(SIDES):
      foot = points.foot_bodies[i]
      front = points.sole_corners[i][2:].mean(axis=0)
      key[f"{side}_toe"] = body_pos[:, foot] + body_rot[:, foot] @ front
    return key, body_rot

  rest, _ = place(np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, len(q[0]))))
  posed, body_rot = place(root_pos, root_rot, q)
  names = (
    "pelvis",
    *(f"{s}_{p}" for s in SIDES for p in ("hip", "knee", "ankle", "toe")),
    "head",
    *(f"{s}_{p}" for s in SIDES for p in ("shoulder", "elbow", "wrist", "hand")),
  )
  rotations = np.tile(np.eye(3), (frames, len(names), 1, 1))
  rotations[:, names.index("pelvis")] = body_rot[:, 0]
  for i, side in enumerate(SIDES):
    hand = points.hand_bodies[i]
    rest_frame = hand_rest_frame(rest[f"{side}_hand"][0] - rest[f"{side}_wrist"][0], side)
    current = body_rot[:, hand] @ points.hand_alignment[i]
    rotations[:, names.index(f"{side}_wrist")] = current @ rest_frame.T
  return HumanMotion(
    fps=fps,
    joint_names=names,
    positions=np.stack([posed[n] for n in names], axis=1),
    rotations=matrix_to_wxyz(rotations),
    rest_positions=np.stack([rest[n][0] for n in names]),
    source={"name": "robot_roundtrip", "format": "test"},
  ).validate()
