"""RobotSpec layout, gains, command ranges and bad input, for both robots."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cwi.robots import get_robot, robot_names
from cwi.robots.feasibility import base_height_range, passive_standing_margin
from cwi.robots.spec import (
  LOWER_KEY_ROLES,
  UPPER_KEY_ROLES,
  HandKeypointFrame,
  pd_gains_from_armature,
)

GROUP_SIZES = {"oli": (12, 17, 2), "g1": (12, 17, 0)}


@pytest.mark.parametrize("name", ["oli", "g1"])
def test_models_compile_with_stated_groups(name):
  spec = get_robot(name)
  raw = spec.compile_raw_model()
  sim = spec.compile_sim_model()
  lower, upper, head = GROUP_SIZES[name]
  assert (len(spec.lower_joints), len(spec.upper_joints), len(spec.head_joints)) == (
    lower,
    upper,
    head,
  )
  hinges = [
    raw.joint(j).name for j in range(raw.njnt) if raw.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
  ]
  assert sorted(hinges) == sorted(spec.joint_names)
  assert sim.nu == spec.num_actions == lower + upper + head
  assert all(
    "waist" in j or "shoulder" in j or "elbow" in j or "wrist" in j for j in spec.upper_joints
  )
  assert all(any(k in j for k in ("hip", "knee", "ankle")) for j in spec.lower_joints)


@pytest.mark.parametrize("name", ["oli", "g1"])
def test_named_frames_exist(name):
  spec = get_robot(name)
  model = spec.compile_raw_model()
  bodies = [
    spec.base_body,
    *spec.foot_bodies,
    *spec.upper_key_bodies.values(),
    *spec.lower_key_bodies.values(),
    *(f.body for f in spec.hand_frames),
  ]
  for body in bodies:
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body) >= 0, body
  for site in [spec.imu_site, *spec.sole_sites, *(f.site for f in spec.hand_frames)]:
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0, site
  for frame in spec.hand_frames:
    assert model.body(model.site(frame.site).bodyid[0]).name == frame.body
  assert set(spec.upper_key_bodies) == set(UPPER_KEY_ROLES)
  assert set(spec.lower_key_bodies) == set(LOWER_KEY_ROLES)


def test_oli_pd_gains_follow_the_armature_convention():
  spec = get_robot("oli")
  hip = spec.joint("left_hip_pitch_joint")
  omega = 2 * math.pi * 10.0
  assert hip.armature == pytest.approx(0.000226 * 25.0**2)
  assert hip.stiffness == pytest.approx(0.14125 * omega**2, rel=1e-6)  # 557.6 N m/rad
  assert hip.damping == pytest.approx(2 * 2.0 * 0.14125 * omega, rel=1e-6)
  # Oli: the full effort limit over Kp (0.251 rad per action unit), not mjlab's G1 quarter.
  assert hip.action_scale == pytest.approx(1.0 * 140.0 / hip.stiffness)
  assert spec.joint("left_ankle_pitch_joint").effort_limit == 84.0  # two 42 N m linkage motors
  assert spec.joint("waist_yaw_joint").effort_limit == 42.0
  assert pd_gains_from_armature(1.0) == pytest.approx((omega**2, 4 * omega))


def test_g1_uses_mjlab_constants():
  from mjlab.asset_zoo.robots.unitree_g1 import g1_constants as g1

  spec = get_robot("g1")
  knee = spec.joint("left_knee_joint")
  assert knee.stiffness == pytest.approx(g1.STIFFNESS_7520_22)
  assert knee.effort_limit == g1.ACTUATOR_7520_22.effort_limit
  assert knee.nominal == g1.KNEES_BENT_KEYFRAME.joint_pos[".*_knee_joint"]
  assert spec.joint("left_ankle_pitch_joint").stiffness == pytest.approx(2 * g1.STIFFNESS_5020)
  assert not spec.has_head


def test_nominal_pose_keeps_oli_soles_flat_and_on_the_ground():
  spec = get_robot("oli")
  model = spec.compile_raw_model()
  data = mujoco.MjData(model)
  data.qpos[:] = model.qpos0
  data.qpos[2] = spec.standing_base_height
  for name, value in spec.nominal_pose().items():
    data.qpos[model.joint(name).qposadr[0]] = value
  mujoco.mj_kinematics(model, data)
  for site in spec.sole_sites:
    assert abs(data.site(site).xpos[2]) < 1e-9
    assert data.site(site).xmat.reshape(3, 3)[2, 2] > math.cos(math.radians(0.1))


def test_command_ranges_are_clipped_to_what_the_robot_reaches():
  oli, g1 = get_robot("oli"), get_robot("g1")
  assert oli.command_ranges.base_height == (0.17, 0.9)  # Oli reaches the paper's whole box
  assert oli.command_ranges.lin_vel_x == (-0.5, 1.0)
  assert oli.command_ranges.ang_vel_z == (-1.2, 1.2)
  assert oli.command_ranges.lin_vel_y == (-0.3, 0.3)
  assert g1.command_ranges.base_height == g1.feasible_base_height  # G1's legs are shorter


@pytest.mark.parametrize("name", ["oli", "g1"])
def test_stored_feasible_base_height_matches_the_model(name):
  spec = get_robot(name)
  result = base_height_range(spec)
  assert result.lowest == pytest.approx(spec.feasible_base_height[0], abs=5e-3)
  assert result.highest == pytest.approx(spec.feasible_base_height[1], abs=5e-3)


def test_oli_highest_base_is_the_straight_leg_length():
  # Hand sum of the URDF's vertical offsets from the base to the sole with straight legs:
  # hip pitch +0.0081917, hip roll -0.0920417, yaw -0.1774, knee -0.1976, ankle -0.385,
  # sole -0.0635.
  straight = -(0.0081917 - 0.0920417 - 0.1774 - 0.1976 - 0.385 - 0.0635)
  assert base_height_range(get_robot("oli")).highest == pytest.approx(straight, abs=2e-3)


def test_passive_standing_margin_separates_stiff_and_soft_ankles():
  # Oli's ankle PD (2 x 728.6 N m/rad) beats m g h (~52.9 kg x 9.81 x ~0.85 m ~ 440 N m/rad);
  # G1's (2 x 28.5 N m/rad, mjlab's gains) does not, so G1 only stands under a balancing policy.
  assert passive_standing_margin(get_robot("oli")) == pytest.approx(
    2 * 728.57 / (52.93 * 9.81 * 0.85), rel=0.05
  )
  assert passive_standing_margin(get_robot("g1")) < 0.5


def test_unknown_robot_names_the_known_ones():
  with pytest.raises(KeyError, match="known robots: oli, g1"):
    get_robot("atlas")
  assert robot_names() == ("oli", "g1")


def test_collinear_hand_keypoints_are_rejected():
  with pytest.raises(ValueError, match="collinear"):
    HandKeypointFrame("left", "s", "b", ((0.0, 0, 0), (0.1, 0, 0), (0.2, 0, 0)))
  with pytest.raises(ValueError, match="3x3"):
    HandKeypointFrame("left", "s", "b", ((0.1, 0, 0), (0, 0.1, 0)))  # type: ignore[arg-type]


def test_spec_rejects_incomplete_key_bodies():
  import dataclasses

  spec = get_robot("oli")
  broken = dict(spec.upper_key_bodies)
  broken.pop("left_hand")
  with pytest.raises(ValueError, match="upper_key_bodies"):
    dataclasses.replace(spec, upper_key_bodies=broken)
  with pytest.raises(ValueError, match="two groups"):
    dataclasses.replace(spec, head_joints=("head_yaw_joint", "left_knee_joint"))


def test_hand_keypoints_define_the_frame():
  spec = get_robot("oli")
  offsets = np.asarray(spec.hand_frames[0].keypoint_offsets)
  assert np.linalg.matrix_rank(offsets) == 3  # 9-D pose determines position and orientation
