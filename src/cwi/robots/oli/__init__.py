"""LimX Oli (HU_D04_01): the paper's 31-DoF humanoid, as the project's own serial MJCF (oli.xml)."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco

from cwi.robots.builtin import BUILTIN_DESCRIPTIONS
from cwi.robots.spec import (
  HAND_KEYPOINT_OFFSETS,
  LEG_PARTS,
  SHOULDER_ELBOW_PARTS,
  WAIST_JOINTS,
  HandKeypointFrame,
  RobotSpec,
  pd_gains_from_armature,
  sided_joint_names,
  sided_key_bodies,
)

if TYPE_CHECKING:  # mjlab's cfgs are built when an entity is, not to read Oli's spec.
  from mjlab.actuator import BuiltinPositionActuatorCfg
  from mjlab.utils.spec_config import CollisionCfg

OLI_XML: Path = Path(__file__).parent / "oli.xml"


def get_spec() -> mujoco.MjSpec:
  return mujoco.MjSpec.from_file(str(OLI_XML))


LOWER_JOINTS = sided_joint_names(LEG_PARTS)
UPPER_JOINTS = (
  *WAIST_JOINTS,
  *sided_joint_names((*SHOULDER_ELBOW_PARTS, "wrist_yaw", "wrist_pitch", "wrist_roll")),
)
HEAD_JOINTS = ("head_yaw_joint", "head_pitch_joint")

# Motor groups: joint patterns -> (effort limit N m, speed limit rad/s), from the published URDF.
# The ankle pitch/roll and waist roll/pitch joints of the real robot are each driven by a pair of
# 42 N m motors through a closed-chain linkage; the serial model gives each of these joints the
# combined limit of the pair (2 x 42 N m), as mjlab does for G1's linkage-driven joints.
MOTOR_GROUPS: dict[tuple[str, ...], tuple[float, float]] = {
  (r".*_hip_(pitch|roll|yaw)_joint", r".*_knee_joint"): (140.0, 5.0),
  (r".*_ankle_(pitch|roll)_joint",): (84.0, 13.6),
  (r"waist_yaw_joint",): (42.0, 13.6),
  (r"waist_(roll|pitch)_joint",): (84.0, 13.6),
  (r".*_shoulder_(pitch|roll|yaw)_joint", r".*_elbow_joint"): (42.0, 19.6),
  (r".*_wrist_(yaw|pitch|roll)_joint", r"head_(yaw|pitch)_joint"): (19.0, 13.0),
}

# Nominal standing pose: knees slightly bent, feet flat (the ankle pitch and roll compensate the
# tilted hip-pitch axis), arms hanging a little away from the body with the elbows bent.
NOMINAL_JOINT_POS: dict[str, float] = {
  r".*_hip_pitch_joint": -0.25,
  r".*_knee_joint": 0.5,
  r".*_ankle_pitch_joint": -0.2738,
  r"left_ankle_roll_joint": 0.0119,
  r"right_ankle_roll_joint": -0.0119,
  r"left_shoulder_roll_joint": 0.12,
  r"right_shoulder_roll_joint": -0.12,
  r".*_elbow_joint": -0.3,
}

FOOT_COLLISION = r"^(left|right)_foot_collision$"


def _collisions() -> tuple[CollisionCfg, ...]:
  from mjlab.utils.spec_config import CollisionCfg

  full = CollisionCfg(
    geom_names_expr=(r".*_collision",),
    contype=1,
    conaffinity=1,
    condim={FOOT_COLLISION: 3, r".*_collision": 1},
    priority={FOOT_COLLISION: 1, r".*": 0},
    friction={FOOT_COLLISION: (0.6,)},
  )
  return (full,)


# Lowest and highest base height standing balanced on flat feet, from
# cwi.robots.feasibility.base_height_range (tests recompute it).
FEASIBLE_BASE_HEIGHT = (0.138, 0.907)


@cache
def _raw_model() -> mujoco.MjModel:
  return get_spec().compile()


def _armature_of(patterns: tuple[str, ...]) -> float:
  """The one armature value (from oli.xml) shared by all joints of a motor group."""
  model = _raw_model()
  values = {
    round(float(model.dof_armature[model.jnt_dofadr[j]]), 9)
    for j in range(model.njnt)
    if any(re.fullmatch(p, model.joint(j).name) for p in patterns)
  }
  if len(values) != 1:
    raise ValueError(f"oli.xml: joints matching {patterns} must share one armature, got {values}")
  return values.pop()


def _motor_gains() -> tuple[tuple[tuple[str, ...], float, float, float], ...]:
  """Per motor group: (joint patterns, effort limit, stiffness, damping)."""
  gains = []
  for patterns, (effort, _speed) in MOTOR_GROUPS.items():
    stiffness, damping = pd_gains_from_armature(_armature_of(patterns))
    gains.append((patterns, effort, stiffness, damping))
  return tuple(gains)


def _actuators() -> tuple[BuiltinPositionActuatorCfg, ...]:
  from mjlab.actuator import BuiltinPositionActuatorCfg

  # armature=None keeps the value written in oli.xml.
  return tuple(
    BuiltinPositionActuatorCfg(
      target_names_expr=patterns, stiffness=stiffness, damping=damping, effort_limit=effort
    )
    for patterns, effort, stiffness, damping in _motor_gains()
  )


OLI_ACTION_SCALE_EFFORT_FRACTION = 1.0
"""Oli's action scale: this fraction of effort limit / stiffness (mjlab's G1 rule uses 0.25). With
Oli's stiff, armature-based gains 0.25 gives 0.063 rad per action unit at the hips (G1: 0.35-0.55),
so PPO's KL budget moves the mean about 1.6 mrad per iteration and the exploration noise is a few
centiradians; 1.0 (0.25 rad at the hips, still below G1's) keeps the action-unit penalties as they
are (measured in docs/cpu_recipe.md section 2). It is part of the exported policy (policy.json's
action_scale): checkpoints trained with another scale do not match it."""


def make_oli_spec() -> RobotSpec:
  action_scale = {
    p: OLI_ACTION_SCALE_EFFORT_FRACTION * effort / stiffness
    for patterns, effort, stiffness, _damping in _motor_gains()
    for p in patterns
  }
  return RobotSpec(
    name="oli",
    description=BUILTIN_DESCRIPTIONS["oli"],
    spec_fn=get_spec,
    lower_joints=LOWER_JOINTS,
    upper_joints=UPPER_JOINTS,
    head_joints=HEAD_JOINTS,
    base_body="base_link",
    imu_site="imu",
    foot_bodies=("left_ankle_roll_link", "right_ankle_roll_link"),
    sole_sites=("left_foot", "right_foot"),
    upper_key_bodies=sided_key_bodies(
      {
        "shoulder": "shoulder_roll_link",
        "elbow": "elbow_link",
        "wrist": "wrist_pitch_link",
        "hand": "hand_manip",
      }
    ),
    lower_key_bodies=sided_key_bodies(
      {"hip": "hip_roll_link", "knee": "knee_link", "ankle": "ankle_roll_link"}
    ),
    head_body="head_pitch_link",
    hand_frames=(
      HandKeypointFrame("left", "left_hand_frame", "left_hand_manip", HAND_KEYPOINT_OFFSETS),
      HandKeypointFrame("right", "right_hand_frame", "right_hand_manip", HAND_KEYPOINT_OFFSETS),
    ),
    nominal_joint_pos=NOMINAL_JOINT_POS,
    actuators_fn=_actuators,
    velocity_limits={p: speed for patterns, (_e, speed) in MOTOR_GROUPS.items() for p in patterns},
    action_scale=action_scale,
    feasible_base_height=FEASIBLE_BASE_HEIGHT,
    collisions_fn=_collisions,
    notes=(
      "serial abstraction of the ankle and waist roll/pitch linkages (combined 84 N m limits)",
    ),
  )
