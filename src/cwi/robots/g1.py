"""Unitree G1 (29 DoF) from mjlab's asset zoo: model, actuators, collisions imported, not copied."""

from __future__ import annotations

from mjlab.actuator import BuiltinPositionActuatorCfg
from mjlab.asset_zoo.robots.unitree_g1 import g1_constants as g1

from cwi.robots.builtin import BUILTIN_DESCRIPTIONS
from cwi.robots.spec import (
  HAND_KEYPOINT_OFFSETS,
  LEG_PARTS,
  SHOULDER_ELBOW_PARTS,
  WAIST_JOINTS,
  HandKeypointFrame,
  RobotSpec,
  sided_joint_names,
  sided_key_bodies,
)

LOWER_JOINTS = sided_joint_names(LEG_PARTS)
UPPER_JOINTS = (
  *WAIST_JOINTS,
  *sided_joint_names((*SHOULDER_ELBOW_PARTS, "wrist_roll", "wrist_pitch", "wrist_yaw")),
)

# Speed limits of the motor behind each of mjlab's G1 actuator groups (the linkage-driven waist
# roll/pitch and ankles use pairs of 5020 motors).
_SPEED_OF_ACTUATOR = {
  id(g1.G1_ACTUATOR_5020): g1.ACTUATOR_5020.velocity_limit,
  id(g1.G1_ACTUATOR_7520_14): g1.ACTUATOR_7520_14.velocity_limit,
  id(g1.G1_ACTUATOR_7520_22): g1.ACTUATOR_7520_22.velocity_limit,
  id(g1.G1_ACTUATOR_4010): g1.ACTUATOR_4010.velocity_limit,
  id(g1.G1_ACTUATOR_WAIST): g1.ACTUATOR_5020.velocity_limit,
  id(g1.G1_ACTUATOR_ANKLE): g1.ACTUATOR_5020.velocity_limit,
}

# The palm sites of mjlab's model are the hand frames (x points out of the palm).
# Lowest and highest base height standing balanced on flat feet, from
# cwi.robots.feasibility.base_height_range (tests recompute it).
FEASIBLE_BASE_HEIGHT = (0.181, 0.794)


def make_g1_spec() -> RobotSpec:
  actuators: tuple[BuiltinPositionActuatorCfg, ...] = tuple(
    a for a in g1.G1_ARTICULATION.actuators if isinstance(a, BuiltinPositionActuatorCfg)
  )
  velocity_limits = {
    p: _SPEED_OF_ACTUATOR[id(a)] for a in g1.G1_ARTICULATION.actuators for p in a.target_names_expr
  }
  return RobotSpec(
    name="g1",
    description=BUILTIN_DESCRIPTIONS["g1"],
    spec_fn=g1.get_spec,
    lower_joints=LOWER_JOINTS,
    upper_joints=UPPER_JOINTS,
    head_joints=(),
    base_body="pelvis",
    imu_site="imu_in_pelvis",
    foot_bodies=("left_ankle_roll_link", "right_ankle_roll_link"),
    sole_sites=("left_foot", "right_foot"),
    upper_key_bodies=sided_key_bodies(
      {
        "shoulder": "shoulder_roll_link",
        "elbow": "elbow_link",
        "wrist": "wrist_pitch_link",
        "hand": "wrist_yaw_link",
      }
    ),
    lower_key_bodies=sided_key_bodies(
      {"hip": "hip_roll_link", "knee": "knee_link", "ankle": "ankle_roll_link"}
    ),
    head_body="torso_link",
    # The palm sites of mjlab's model are the hand frames (x points out of the palm).
    hand_frames=(
      HandKeypointFrame("left", "left_palm", "left_wrist_yaw_link", HAND_KEYPOINT_OFFSETS),
      HandKeypointFrame("right", "right_palm", "right_wrist_yaw_link", HAND_KEYPOINT_OFFSETS),
    ),
    nominal_joint_pos=dict(g1.KNEES_BENT_KEYFRAME.joint_pos or {}),
    actuators_fn=lambda: actuators,
    velocity_limits=velocity_limits,
    action_scale=dict(g1.G1_ACTION_SCALE),
    feasible_base_height=FEASIBLE_BASE_HEIGHT,
    collisions_fn=lambda: (g1.FULL_COLLISION,),
    notes=("the head rides on torso_link (no neck joints)",),
  )
