"""Calibration, mapping and shaping of the teleop on hand-computed cases (synthetic robot:
hands at (0.1, +-0.25, 0) with identity orientation, shoulders 0.4 m above, arm 0.5 m), the
export/spec config, and the keyboard's pure key logic."""

from __future__ import annotations

import io
import math
import time

import numpy as np
import pytest

from cwi.deploy.teleop.keyboard import (
  HEIGHT_STEP,
  VELOCITY_STEP,
  KeyboardSource,
  initial_key_state,
  key_command,
  split_keys,
)
from cwi.deploy.teleop.mapping import (
  SHOULDER_PER_EYE_HEIGHT,
  CalibrationError,
  CommandShaper,
  Targets,
  TeleopConfig,
  apply_deadzone,
  calibrate,
  map_frame,
  quat_from_matrix,
  rot_up,
)
from cwi.deploy.teleop.messages import XrFrame, validate_message
from cwi.deploy.teleop.testing import synthetic_metadata

EYE = 1.6
SHOULDER = EYE * SHOULDER_PER_EYE_HEIGHT
ARM = 0.625
"""The operator's arms hang this far below the shoulders: scale = 0.5 / 0.625 = 0.8."""
SCALE = 0.5 / ARM


@pytest.fixture(scope="module")
def config() -> TeleopConfig:
  return TeleopConfig.from_metadata(synthetic_metadata())


def quat_up(angle: float) -> list[float]:
  """WebXR quaternion (x, y, z, w) of a turn about the vertical."""
  return [0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)]


def frame(
  heading: float = 0.0,
  head_quat: list[float] | None = None,
  left: tuple = (0.0, 0.0, 0.0),
  right: tuple = (0.0, 0.0, 0.0),
  left_quat: list[float] | None = None,
  axes_left: tuple = (0.0, 0.0, 0.0, 0.0),
  axes_right: tuple = (0.0, 0.0, 0.0, 0.0),
  buttons: tuple = (0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
) -> XrFrame:
  """An operator facing `heading` (about +y) in the neutral pose, hands displaced by `left` /
  `right` in the operator's own (WebXR-axis) frame."""
  turn = rot_up(heading)

  def hand(x: float, offset: tuple, quat: list[float] | None, axes: tuple) -> dict:
    pos = turn @ (np.array([x, SHOULDER - ARM, -0.05]) + np.array(offset))
    return {
      "pos": pos.tolist(),
      "quat": quat or quat_up(heading),
      "buttons": list(buttons),
      "axes": list(axes),
    }

  message = {
    "v": 1,
    "type": "xr",
    "t": 0.0,
    "head": {"pos": [0.0, EYE, 0.0], "quat": head_quat or quat_up(heading)},
    "left": hand(-0.2, left, left_quat, axes_left),
    "right": hand(0.2, right, None, axes_right),
  }
  result = validate_message(message)
  assert isinstance(result, XrFrame)
  return result


def test_neutral_pose_maps_to_the_nominal_hand_keypoints_whatever_the_heading(config):
  for heading in (0.0, 1.0, -2.5):
    calib = calibrate(frame(heading), config)
    assert calib.shoulder_height == pytest.approx(SHOULDER)
    assert calib.arm_length == pytest.approx(ARM) and calib.scale == pytest.approx(SCALE)
    targets = map_frame(frame(heading), calib, config, config.neutral_hand_keypoints)
    np.testing.assert_allclose(targets.hands, config.neutral_hand_keypoints, atol=1e-12)
    np.testing.assert_allclose(targets.head, [0.0, 0.0], atol=1e-12)
  # Nominal keypoints: site origin + the identity-oriented offsets.
  np.testing.assert_allclose(
    config.neutral_hand_keypoints[:9], [0.2, 0.25, 0, 0.1, 0.35, 0, 0.1, 0.25, 0.1]
  )


def test_axis_convention_and_arm_scale(config):
  """WebXR -z (forward) -> robot +x, +x (right) -> -y, +y (up) -> +z; scaled by 0.8; in the
  operator's frame of calibration (here facing WebXR +x, heading -pi/2)."""
  heading = -math.pi / 2
  calib = calibrate(frame(heading), config)
  neutral = config.neutral_hand_keypoints.reshape(2, 3, 3)
  for offset, robot_axis in (((0, 0, -0.1), 0), ((0.1, 0, 0), 1), ((0, 0.1, 0), 2)):
    hands = map_frame(frame(heading, left=offset), calib, config, neutral.ravel()).hands
    moved = hands.reshape(2, 3, 3) - neutral
    expected = np.zeros(3)
    expected[robot_axis] = (-1.0 if robot_axis == 1 else 1.0) * 0.1 * SCALE
    np.testing.assert_allclose(moved[0], np.tile(expected, (3, 1)), atol=1e-12)
    np.testing.assert_allclose(moved[1], 0.0, atol=1e-12)


def test_hand_orientation_follows_the_controller_rotation_since_calibration(config):
  calib = calibrate(frame(), config)
  theta = 0.4  # controller turned left about the vertical -> robot hand about +z
  hands = map_frame(
    frame(left_quat=quat_up(theta)), calib, config, config.neutral_hand_keypoints
  ).hands
  origin = np.array([0.1, 0.25, 0.0])
  points = hands.reshape(2, 3, 3)[0] - origin
  np.testing.assert_allclose(points[0], [0.1 * math.cos(theta), 0.1 * math.sin(theta), 0.0])
  np.testing.assert_allclose(points[2], [0.0, 0.0, 0.1], atol=1e-12)
  assert quat_from_matrix(rot_up(theta)) == pytest.approx(quat_up(theta))


def test_hands_stay_within_the_robots_reach(config):
  calib = calibrate(frame(), config)
  hands = map_frame(frame(right=(0, 0, -3.0)), calib, config, config.neutral_hand_keypoints).hands
  origin = hands.reshape(2, 3, 3)[1, 0] - [0.1, 0.0, 0.0]
  shoulder = np.array([0.1, -0.25, 0.4])
  assert np.linalg.norm(origin - shoulder) == pytest.approx(0.5)
  assert origin[0] > 0.4  # pulled onto the sphere, still forward


def test_head_yaw_and_pitch_relative_to_calibration_are_clipped(config):
  down = 0.1  # looking 0.1 rad down at calibration: that is the neck's zero
  pitch_quat = [-math.sin(down / 2), 0.0, 0.0, math.cos(down / 2)]
  calib = calibrate(frame(head_quat=pitch_quat), config)
  assert calib.pitch == pytest.approx(down)
  turned = map_frame(frame(head_quat=quat_up(0.3)), calib, config, config.neutral_hand_keypoints)
  np.testing.assert_allclose(turned.head, [0.3, -down], atol=1e-12)
  far = map_frame(frame(head_quat=quat_up(1.5)), calib, config, config.neutral_hand_keypoints)
  assert far.head[0] == pytest.approx(0.9)  # soft limit: 0.9 of [-1, 1]


def test_thumbsticks_deadzone_buttons_and_deadman(config):
  calib = calibrate(frame(), config)
  assert apply_deadzone(0.1, 0.15) == 0.0
  assert apply_deadzone(-0.575, 0.15) == pytest.approx(-0.5)
  assert apply_deadzone(1.0, 0.15) == 1.0
  keep = config.neutral_hand_keypoints

  def velocity(axes_left=(0, 0, 0, 0), axes_right=(0, 0, 0, 0)):
    return map_frame(frame(axes_left=axes_left, axes_right=axes_right), calib, config, keep)

  np.testing.assert_allclose(velocity((0, 0, 0.1, -0.1)).velocity, 0.0)
  np.testing.assert_allclose(velocity((0, 0, 0, -0.575)).velocity, [0.5, 0, 0])
  np.testing.assert_allclose(velocity((0, 0, -1.0, 1.0)).velocity, [-0.5, 0.3, 0])
  np.testing.assert_allclose(velocity(axes_right=(0, 0, 1.0, 0)).velocity, [0, 0, -1.2])
  lower = map_frame(frame(buttons=(0, 1, 0, 0, 1, 0)), calib, config, keep)
  raise_ = map_frame(frame(buttons=(0, 1, 0, 0, 0, 1)), calib, config, keep)
  assert (lower.height_rate, raise_.height_rate) == (-0.25, 0.25)
  assert lower.deadman
  assert not map_frame(frame(buttons=(1, 0.3, 0, 0, 0, 0)), calib, config, keep).deadman


def test_calibration_rejects_implausible_poses(config):
  with pytest.raises(CalibrationError, match="eye height"):
    calibrate(
      validate_message({**_message(frame()), "head": {"pos": [0, 0.1, 0], "quat": [0, 0, 0, 1]}}),
      config,
    )
  raised = _message(frame(left=(0, 0.5, 0), right=(0, 0.5, 0)))
  with pytest.raises(CalibrationError, match="arm length"):
    calibrate(validate_message(raised), config)
  with pytest.raises(CalibrationError, match="both controllers"):
    calibrate(validate_message({**_message(frame()), "left": None}), config)


def _message(f: XrFrame) -> dict:
  def controller(c):
    return {
      "pos": c.pose.pos.tolist(),
      "quat": c.pose.quat.tolist(),
      "buttons": list(c.buttons),
      "axes": list(c.axes),
    }

  head = {"pos": f.head.pos.tolist(), "quat": f.head.quat.tolist()}
  return {
    "v": 1,
    "type": "xr",
    "t": f.t,
    "head": head,
    "left": controller(f.left),
    "right": controller(f.right),
  }


def test_shaper_low_pass_rate_limits_clipping_and_hold(config):
  shaper = CommandShaper(config)
  neutral = config.neutral_hand_keypoints
  go = Targets(velocity=np.array([5.0, 0.0, -5.0]), head=np.array([0.5, 0.0]), hands=neutral + 0.3)
  loco, head, hands = shaper.step(0.02, go)
  # Velocity: at most 1.5 m/s^2 * 0.02 s; yaw rate 3 rad/s^2; hands 1 m/s per coordinate.
  assert loco[0] == pytest.approx(0.03) and loco[2] == pytest.approx(-0.06)
  np.testing.assert_allclose(hands - neutral, 0.02)
  assert loco[3] == pytest.approx(0.8)
  for _ in range(200):
    loco, head, hands = shaper.step(0.02, go)
  np.testing.assert_allclose(loco, [1.0, 0.0, -1.2, 0.8])  # clipped to the command ranges
  np.testing.assert_allclose(head, [0.5, 0.0], atol=1e-6)
  np.testing.assert_allclose(hands, neutral + 0.3, atol=1e-6)
  # Base height: 0.25 m/s for 0.2 s moves the target by 0.05; the output follows, then clips.
  up = Targets(velocity=np.zeros(3), head=head, hands=hands, height_rate=0.25)
  for _ in range(10):
    shaper.step(0.02, up)
  assert shaper.height_target == pytest.approx(0.85)
  for _ in range(100):
    loco, *_ = shaper.step(0.02, up)
  assert loco[3] == pytest.approx(0.9)
  # Hold: zero velocity at once, height / head / hands where they are.
  before = shaper.step(0.02, go)
  held = shaper.step(0.02, None)
  np.testing.assert_allclose(held[0], [0.0, 0.0, 0.0, before[0][3]])
  np.testing.assert_allclose(held[1], before[1])
  np.testing.assert_allclose(held[2], before[2])


def test_config_from_metadata_names_bad_fields():
  meta = synthetic_metadata()
  with pytest.raises(ValueError, match=r"command_ranges\.lin_vel_y"):
    TeleopConfig.from_metadata(
      {**meta, "command_ranges": {**meta["command_ranges"], "lin_vel_y": [1]}}
    )
  bad_frames = [{**meta["hand_frames"][0], "keypoint_offsets": [[0, 0, 0]]}, meta["hand_frames"][1]]
  with pytest.raises(ValueError, match=r"hand_frames\[0\].keypoint_offsets"):
    TeleopConfig.from_metadata({**meta, "hand_frames": bad_frames})
  with pytest.raises(ValueError, match=r"teleop\.arm_length"):
    TeleopConfig.from_metadata({**meta, "teleop": {**meta["teleop"], "arm_length": "long"}})
  with pytest.raises(ValueError, match="no 'teleop' geometry"):
    TeleopConfig.from_metadata({**meta, "teleop": None, "robot": "no-such-robot"})


def test_config_from_spec_matches_the_models_nominal_hand_keypoints():
  """The export-free path: Oli's nominal hand keypoints computed independently with MuJoCo."""
  import mujoco

  from cwi.robots import get_robot
  from cwi.robots.spec import set_joint_positions

  spec = get_robot("oli")
  config = TeleopConfig.from_spec(spec)
  model = spec.compile_raw_model()
  data = mujoco.MjData(model)
  set_joint_positions(model, data, spec.nominal_pose())
  mujoco.mj_kinematics(model, data)
  base = data.body(spec.base_body)
  expected = []
  for f in spec.hand_frames:
    site = data.site(f.site)
    for offset in f.keypoint_offsets:
      world = site.xpos + site.xmat.reshape(3, 3) @ np.array(offset)
      expected.append(base.xmat.reshape(3, 3).T @ (world - base.xpos))
  np.testing.assert_allclose(config.neutral_hand_keypoints, np.ravel(expected), atol=1e-9)
  assert config.head_joints == spec.head_joints
  # An export without the `teleop` block: the geometry comes from the robot's spec.
  meta = {
    "robot": "oli",
    "command_ranges": spec.command_ranges.as_dict(),
    "hand_frames": [
      {"side": f.side, "keypoint_offsets": f.keypoint_offsets} for f in spec.hand_frames
    ],
    "joints": [
      {"name": j.name, "group": j.group, "lower": j.lower, "upper": j.upper} for j in spec.joints
    ],
  }
  from_export = TeleopConfig.from_metadata(meta)
  np.testing.assert_allclose(from_export.neutral_hand_keypoints, config.neutral_hand_keypoints)
  np.testing.assert_allclose(from_export.head_limits, config.head_limits)
  assert config.initial_height == pytest.approx(spec.standing_base_height)
  yaw = spec.joint("head_yaw_joint")
  assert config.head_limits[0, 1] == pytest.approx(0.9 * yaw.upper)  # symmetric range


def test_key_command_steps_and_clips(config):
  state = initial_key_state(config)
  assert state.height == 0.8
  for _ in range(3):
    state = key_command("w", state, config)
  assert state.velocity == (round(3 * VELOCITY_STEP, 6), 0.0, 0.0)
  for key in "aaaaaaaa":  # 0.8 m/s asked, range 0.3
    state = key_command(key, state, config)
  assert state.velocity[1] == 0.3
  state = key_command("e", key_command("f", state, config), config)
  assert state.height == pytest.approx(0.8 - HEIGHT_STEP) and state.velocity[2] == -0.2
  state = key_command(" ", state, config)
  assert state.velocity == (0.0, 0.0, 0.0)
  for _ in range(20):
    state = key_command("left", key_command("down", state, config), config)
  assert (state.head_yaw, state.head_pitch) == (
    pytest.approx(0.9),
    pytest.approx(0.64),
  )  # soft: 0.1 + 0.9 * 0.6
  assert key_command("z", state, config) == state
  assert split_keys("w\x1b[Aq\x1b[") == (["w", "up", "q"], "\x1b[")
  assert split_keys("\x1b[D\x1bx") == (["left", "x"], "")


def test_keyboard_source_reads_a_stream(config):
  source = KeyboardSource(config, stream=io.StringIO("wwr\x1b[D"))
  deadline = time.monotonic() + 2.0
  while source.state.head_yaw == 0.0 and time.monotonic() < deadline:
    time.sleep(0.01)
  command = None
  for i in range(200):
    command = source.command(i * 0.02)
  source.close()
  assert command is not None and not command.hold
  np.testing.assert_allclose(command.loco, [0.2, 0.0, 0.0, 0.85], atol=1e-6)
  np.testing.assert_allclose(command.head, [0.1, 0.0], atol=1e-6)
  np.testing.assert_allclose(command.hand_keypoints, config.neutral_hand_keypoints)
