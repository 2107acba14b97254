"""From the operator's headset and controllers to the student's commands (`DeployCommand`).

Axis convention (fixed): WebXR's `local-floor` space has x right, y up, -z forward; the robot's
base frame has x forward, y left, z up, so a WebXR vector v is `WEBXR_TO_ROBOT @ v` in robot axes
(robot x = -z, y = -x, z = y). Everything the operator does is first expressed in the operator
frame fixed at calibration (the headset's heading then, about the vertical), then in robot axes;
the base frame is taken as upright (its pitch and roll are not known to the teleop).

Calibration: the operator stands upright, looks straight ahead and lets both arms hang straight
down at the sides (about the robot's nominal arm pose, see `teleop_geometry`). The shoulder height
is estimated from the eye height (anthropometric ratio, `SHOULDER_PER_EYE_HEIGHT`), the arm length
as the shoulder height minus the controllers' height (a hanging straight arm), and the hands are
scaled by robot arm length / operator arm length. Calibration stores the heading, the head pitch
and both controller poses.

Hands: a controller's displacement since calibration, scaled, moves the robot's hand frame from
its nominal pose; its rotation since calibration rotates the hand frame from its nominal
orientation; the frame's origin is kept within the robot's reach (a sphere of the arm length
around the shoulder). The calibration pose therefore maps exactly to the nominal hand keypoints.
The keypoints are the hand frame's `keypoint_offsets` mapped by that pose, as the training env
forms `hand_keypoints` (`cwi.env.mdp.hand_keypoints_b`).

Head: the headset's yaw relative to the calibration heading and its pitch relative to the pitch
at calibration go to the neck joints whose names contain 'yaw' / 'pitch' (positive yaw = look
left, positive pitch = look down, as joints about +z / +y), clipped to the joints' soft range.

Locomotion: left thumbstick forward/back -> v_x, left/right -> v_y; right thumbstick left/right ->
yaw rate; a deadzone, then full deflection = the end of the command range on that side. A/X held
lowers the base height target, B/Y held raises it (`height_rate`). The squeeze (grip) button of
either controller is the dead-man: released = hold.

`CommandShaper` then low-passes (first order), rate-limits and clips every command, so neither a
network hiccup nor a twitch of the operator reaches the policy as a step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from cwi.deploy.commands import HAND_KEYPOINTS_SIZE
from cwi.deploy.teleop.messages import Controller, XrFrame
from cwi.geometry import matrix_to_wxyz, rot_y, wxyz_to_matrix, wxyz_to_xyzw, xyzw_to_wxyz

if TYPE_CHECKING:
  from cwi.robots.spec import RobotSpec

WEBXR_TO_ROBOT = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""robot (x fwd, y left, z up) = WEBXR_TO_ROBOT @ webxr (x right, y up, -z fwd)."""
LOCO_FIELDS = ("lin_vel_x", "lin_vel_y", "ang_vel_z", "base_height")
SIDES = ("left", "right")

# xr-standard gamepad mapping (WebXR Gamepads Module).
BUTTON_TRIGGER, BUTTON_SQUEEZE, BUTTON_STICK, BUTTON_LOWER, BUTTON_UPPER = 0, 1, 3, 4, 5
PRESSED = 0.5
"""A button value at or above this counts as pressed."""

# Anthropometric ratios of stature (Winter, Biomechanics and Motor Control of Human Movement).
EYE_HEIGHT_RATIO = 0.936
SHOULDER_HEIGHT_RATIO = 0.818
SHOULDER_PER_EYE_HEIGHT = SHOULDER_HEIGHT_RATIO / EYE_HEIGHT_RATIO
EYE_HEIGHT_RANGE = (1.0, 2.2)
"""Plausible standing eye heights (m) above the floor; outside, the space is not local-floor."""
ARM_LENGTH_RANGE = (0.35, 1.0)
"""Plausible operator arm lengths (m), shoulder to grip."""
SOFT_LIMIT_FACTOR = 0.9
"""As `RobotSpec.soft_joint_pos_limit_factor`: the head command stays in the soft range."""


class CalibrationError(ValueError):
  """The frame cannot calibrate (controller missing, implausible pose); the message says why."""


# Rotations.


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
  """(3, 3) rotation of a unit quaternion in WebXR's (x, y, z, w) order."""
  return wxyz_to_matrix(xyzw_to_wxyz(np.asarray(quat, dtype=np.float64).reshape(4)))


def quat_from_matrix(rot: np.ndarray) -> np.ndarray:
  """(x, y, z, w) of a rotation matrix (for tests and the page's scripted trajectory)."""
  return wxyz_to_xyzw(matrix_to_wxyz(np.asarray(rot, dtype=np.float64)))


def rot_up(angle: float) -> np.ndarray:
  """WebXR rotation by `angle` about the vertical (+y): positive turns -z (forward) to -x (left)."""
  return rot_y(angle)


def yaw_pitch(rot: np.ndarray) -> tuple[float, float]:
  """Yaw (about +y, positive = looking left) and pitch (positive = looking down) of a WebXR
  orientation's forward axis (-z)."""
  fx, fy, fz = -rot[:, 2]
  return math.atan2(-fx, -fz), math.atan2(-fy, math.hypot(fx, fz))


# The robot's side.


def teleop_geometry(spec: RobotSpec) -> dict[str, Any]:
  """The robot geometry the mapping needs, at the nominal pose, in the base frame; JSON-ready
  (for the export's `teleop` block, so a deploy machine needs no MuJoCo model).

  `neutral_hand_pos` / `neutral_hand_rot`: the hand sites' origins and orientations (hand_frames
  order); `shoulders`: the shoulder key bodies' origins; `arm_length`: per side |shoulder - elbow|
  + |elbow - hand site| (pose-independent); `standing_base_height`."""
  _, data = spec.nominal_kinematics()
  base = data.body(spec.base_body)
  base_rot_t = base.xmat.reshape(3, 3).T

  def in_base(p: np.ndarray) -> np.ndarray:
    return base_rot_t @ (p - base.xpos)

  hand_pos, hand_rot, shoulders, arms = [], [], [], []
  for frame in spec.hand_frames:
    site = data.site(frame.site)
    shoulder = in_base(data.body(spec.upper_key_bodies[f"{frame.side}_shoulder"]).xpos)
    elbow = in_base(data.body(spec.upper_key_bodies[f"{frame.side}_elbow"]).xpos)
    hand = in_base(site.xpos)
    hand_pos.append(hand.tolist())
    hand_rot.append((base_rot_t @ site.xmat.reshape(3, 3)).tolist())
    shoulders.append(shoulder.tolist())
    arms.append(float(np.linalg.norm(shoulder - elbow) + np.linalg.norm(elbow - hand)))
  return {
    "neutral_hand_pos": hand_pos,
    "neutral_hand_rot": hand_rot,
    "shoulders": shoulders,
    "arm_length": float(np.mean(arms)),
    "standing_base_height": float(spec.standing_base_height),
  }


def _array(value: Any, field: str, shape: tuple[int, ...]) -> np.ndarray:
  try:
    array = np.asarray(value, dtype=np.float64)
  except (TypeError, ValueError):
    raise ValueError(f"policy.json: {field}: expected numbers of shape {shape}") from None
  if array.shape != shape or not np.all(np.isfinite(array)):
    raise ValueError(f"policy.json: {field}: expected finite numbers of shape {shape}")
  return array


@dataclass(frozen=True)
class TeleopConfig:
  """What the mapping knows of the robot (all from an export's policy.json) and its tuning."""

  ranges: dict[str, tuple[float, float]]
  """Command ranges by LOCO_FIELDS name."""
  keypoint_offsets: np.ndarray
  """(2, 3, 3) per hand (hand_frames order) its three keypoints in the hand site frame."""
  head_joints: tuple[str, ...]
  head_limits: np.ndarray
  """(H, 2) the neck joints' soft range."""
  neutral_hand_pos: np.ndarray
  """(2, 3) hand site origins at the nominal pose, base frame."""
  neutral_hand_rot: np.ndarray
  """(2, 3, 3) hand site orientations at the nominal pose, base frame."""
  shoulders: np.ndarray
  """(2, 3) shoulder origins, base frame: the centres of the reach clip."""
  arm_length: float
  """Robot arm length (m): the reach radius and the numerator of the hand scale."""
  standing_base_height: float
  # Tuning (ours; the paper's teleop is not specified at this level).
  deadzone: float = 0.15
  height_rate: float = 0.25
  """Base height change (m/s) while a height button is held."""
  operator_arm_length: float | None = None
  """Override the measured operator arm length (m)."""
  tau: dict[str, float] = field(
    default_factory=lambda: {"velocity": 0.1, "height": 0.1, "head": 0.05, "hands": 0.05}
  )
  """First-order low-pass time constants (s) by command group."""
  max_rate: dict[str, float] = field(
    default_factory=lambda: {"velocity": 1.5, "yaw": 3.0, "height": 0.3, "head": 3.0, "hands": 1.0}
  )
  """Rate limits: m/s^2 for v_x, v_y ('velocity'), rad/s^2 yaw rate, m/s base height, rad/s neck,
  m/s per hand keypoint coordinate."""
  hold_timeout_s: float = 0.2
  """No valid message for this long: hold."""

  @classmethod
  def from_metadata(cls, meta: dict, **tuning: Any) -> TeleopConfig:
    """From an export's policy.json; its `teleop` block gives the geometry, or (older exports)
    it is computed from the robot's spec (needs MuJoCo and cwi.robots)."""
    if not isinstance(meta, dict):
      raise ValueError("policy.json: expected a JSON object")
    ranges_in = meta.get("command_ranges")
    if not isinstance(ranges_in, dict):
      raise ValueError("policy.json: command_ranges: expected an object of [lo, hi] ranges")
    ranges = {}
    for name in LOCO_FIELDS:
      lo, hi = _array(ranges_in.get(name), f"command_ranges.{name}", (2,))
      if lo > hi:
        raise ValueError(f"policy.json: command_ranges.{name}: expected lo <= hi, got {lo, hi}")
      ranges[name] = (float(lo), float(hi))
    frames = meta.get("hand_frames")
    if not isinstance(frames, list) or [f.get("side") for f in frames if isinstance(f, dict)] != [
      "left",
      "right",
    ]:
      raise ValueError("policy.json: hand_frames: expected [left, right] frames")
    offsets = np.stack(
      [
        _array(f.get("keypoint_offsets"), f"hand_frames[{i}].keypoint_offsets", (3, 3))
        for i, f in enumerate(frames)
      ]
    )
    joints = meta.get("joints")
    if not isinstance(joints, list) or not all(isinstance(j, dict) for j in joints):
      raise ValueError("policy.json: joints: expected a list of joint objects")
    head = [j for j in joints if j.get("group") == "head"]
    names = tuple(str(j.get("name")) for j in head)
    limits = np.zeros((len(head), 2))
    factor = float(meta.get("soft_joint_pos_limit_factor", SOFT_LIMIT_FACTOR))
    for i, j in enumerate(head):
      where = f"joints[{j.get('name')}].lower/upper"
      lo, hi = _array([j.get("lower"), j.get("upper")], where, (2,))
      mid, half = (lo + hi) / 2.0, factor * (hi - lo) / 2.0
      limits[i] = (mid - half, mid + half)
    geometry = meta.get("teleop")
    if geometry is None:
      try:
        from cwi.robots import get_robot

        geometry = teleop_geometry(get_robot(str(meta.get("robot"))))
      except Exception as error:
        raise ValueError(
          "policy.json has no 'teleop' geometry block and the robot's model could not be "
          f"loaded to compute it ({type(error).__name__}: {error})"
        ) from error
    if not isinstance(geometry, dict):
      raise ValueError("policy.json: teleop: expected an object")
    return cls(
      ranges=ranges,
      keypoint_offsets=offsets,
      head_joints=names,
      head_limits=limits,
      neutral_hand_pos=_array(geometry.get("neutral_hand_pos"), "teleop.neutral_hand_pos", (2, 3)),
      neutral_hand_rot=_array(
        geometry.get("neutral_hand_rot"), "teleop.neutral_hand_rot", (2, 3, 3)
      ),
      shoulders=_array(geometry.get("shoulders"), "teleop.shoulders", (2, 3)),
      arm_length=float(_array(geometry.get("arm_length"), "teleop.arm_length", ())),
      standing_base_height=float(
        _array(geometry.get("standing_base_height"), "teleop.standing_base_height", ())
      ),
      **tuning,
    )

  @classmethod
  def from_spec(cls, spec: RobotSpec, **tuning: Any) -> TeleopConfig:
    """The config an export of this robot would give (tests, and deploying without an export)."""
    meta = {
      "robot": spec.name,
      "command_ranges": spec.command_ranges.as_dict(),
      "hand_frames": [
        {"side": f.side, "keypoint_offsets": [list(p) for p in f.keypoint_offsets]}
        for f in spec.hand_frames
      ],
      "joints": [
        {"name": j.name, "group": j.group, "lower": j.lower, "upper": j.upper}
        for j in spec.joints
        if j.group == "head"
      ],
      "soft_joint_pos_limit_factor": spec.soft_joint_pos_limit_factor,
      "teleop": teleop_geometry(spec),
    }
    return cls.from_metadata(meta, **tuning)

  def with_tuning(self, **tuning: Any) -> TeleopConfig:
    return replace(self, **tuning)

  def hand_keypoints(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(18,) keypoints of hand frames at origins (2, 3), orientations (2, 3, 3), base frame."""
    points = pos[:, None, :] + np.einsum("hij,hpj->hpi", rot, self.keypoint_offsets)
    return points.reshape(HAND_KEYPOINTS_SIZE)

  @property
  def neutral_hand_keypoints(self) -> np.ndarray:
    return self.hand_keypoints(self.neutral_hand_pos, self.neutral_hand_rot)

  @property
  def initial_height(self) -> float:
    return float(np.clip(self.standing_base_height, *self.ranges["base_height"]))

  @property
  def neutral_head(self) -> np.ndarray:
    return np.clip(np.zeros(len(self.head_joints)), self.head_limits[:, 0], self.head_limits[:, 1])


# Calibration and mapping.


@dataclass(frozen=True)
class Calibration:
  heading: float
  """Headset yaw at calibration (rad, about WebXR +y): the operator frame's forward."""
  pitch: float
  """Headset pitch at calibration (rad): the neck's zero."""
  hand_pos: np.ndarray
  """(2, 3) controller positions at calibration (WebXR)."""
  hand_rot: np.ndarray
  """(2, 3, 3) controller orientations at calibration (WebXR)."""
  eye_height: float
  shoulder_height: float
  arm_length: float
  """Operator arm length (m), measured or given."""
  scale: float
  """Robot arm length / operator arm length."""

  @property
  def to_robot(self) -> np.ndarray:
    """(3, 3) WebXR world vectors -> robot axes in the operator frame."""
    return WEBXR_TO_ROBOT @ rot_up(self.heading).T


def calibrate(frame: XrFrame, config: TeleopConfig) -> Calibration:
  """Calibrate on this frame: the operator in the neutral pose (see the module docstring)."""
  if frame.left is None or frame.right is None:
    raise CalibrationError("calibration needs both controllers tracked")
  head_rot = quat_to_matrix(frame.head.quat)
  heading, pitch = yaw_pitch(head_rot)
  eye = float(frame.head.pos[1])
  if not EYE_HEIGHT_RANGE[0] <= eye <= EYE_HEIGHT_RANGE[1]:
    raise CalibrationError(
      f"calibration: eye height {eye:.2f} m is outside {EYE_HEIGHT_RANGE} m; stand upright "
      "(and use the local-floor reference space)"
    )
  shoulder = SHOULDER_PER_EYE_HEIGHT * eye
  hands = (frame.left, frame.right)
  if config.operator_arm_length is not None:
    arm = float(config.operator_arm_length)
  else:
    arm = float(np.mean([shoulder - c.pose.pos[1] for c in hands]))
    if not ARM_LENGTH_RANGE[0] <= arm <= ARM_LENGTH_RANGE[1]:
      raise CalibrationError(
        f"calibration: measured arm length {arm:.2f} m (shoulder height {shoulder:.2f} m minus "
        f"the controllers' height) is outside {ARM_LENGTH_RANGE} m; let both arms hang straight "
        "down at the sides"
      )
  return Calibration(
    heading=heading,
    pitch=pitch,
    hand_pos=np.stack([c.pose.pos for c in hands]),
    hand_rot=np.stack([quat_to_matrix(c.pose.quat) for c in hands]),
    eye_height=eye,
    shoulder_height=shoulder,
    arm_length=arm,
    scale=config.arm_length / arm,
  )


@dataclass(frozen=True)
class Targets:
  """What the operator asks for right now, before smoothing (`CommandShaper` shapes it)."""

  velocity: np.ndarray
  """(3,) v_x, v_y, yaw rate."""
  head: np.ndarray
  hands: np.ndarray
  """(18,) hand keypoints, base frame."""
  height_rate: float = 0.0
  """Base height target change (m/s)."""
  height: float | None = None
  """An absolute base height target (the keyboard); overrides height_rate."""
  deadman: bool = True


def apply_deadzone(value: float, deadzone: float) -> float:
  """0 inside the deadzone, then linear to +-1 at full deflection (no jump at its edge)."""
  magnitude = abs(value)
  if magnitude <= deadzone:
    return 0.0
  return math.copysign(min(1.0, (magnitude - deadzone) / (1.0 - deadzone)), value)


def stick_to_range(value: float, lo: float, hi: float) -> float:
  """Deflection in [-1, 1] -> command: +1 = hi, -1 = lo, 0 = 0 (ranges may be asymmetric)."""
  return value * hi if value >= 0.0 else -value * lo


def map_hand(
  controller: Controller, side: int, calib: Calibration, config: TeleopConfig
) -> tuple[np.ndarray, np.ndarray]:
  """The robot hand frame (origin, orientation; base frame) for a controller pose."""
  to_robot = calib.to_robot
  delta = to_robot @ (controller.pose.pos - calib.hand_pos[side])
  pos = config.neutral_hand_pos[side] + calib.scale * delta
  reach = pos - config.shoulders[side]
  distance = float(np.linalg.norm(reach))
  if distance > config.arm_length:
    pos = config.shoulders[side] + reach * (config.arm_length / distance)
  turn = quat_to_matrix(controller.pose.quat) @ calib.hand_rot[side].T
  rot = (to_robot @ turn @ to_robot.T) @ config.neutral_hand_rot[side]
  return pos, rot


def map_head(frame: XrFrame, calib: Calibration, config: TeleopConfig) -> np.ndarray:
  """Neck joint targets from the headset orientation relative to calibration."""
  yaw, pitch = yaw_pitch(rot_up(calib.heading).T @ quat_to_matrix(frame.head.quat))
  angles = {"yaw": yaw, "pitch": pitch - calib.pitch}
  head = np.array(
    [next((a for key, a in angles.items() if key in name), 0.0) for name in config.head_joints]
  )
  return np.clip(head, config.head_limits[:, 0], config.head_limits[:, 1])


def map_frame(
  frame: XrFrame, calib: Calibration, config: TeleopConfig, previous_hands: np.ndarray
) -> Targets:
  """One XR frame -> targets; a controller that is not tracked keeps its hand at
  `previous_hands` (18,) and contributes no stick or buttons."""
  hands = np.array(previous_hands, dtype=np.float64).reshape(2, 9)
  for side, controller in enumerate((frame.left, frame.right)):
    if controller is not None:
      pos, rot = map_hand(controller, side, calib, config)
      hands[side] = (pos[None, :] + config.keypoint_offsets[side] @ rot.T).reshape(9)
  zero = Controller(frame.head, (), ())
  left, right = frame.left or zero, frame.right or zero
  dz = config.deadzone
  lx, ly = (apply_deadzone(a, dz) for a in left.stick)
  rx, _ = (apply_deadzone(a, dz) for a in right.stick)
  velocity = np.array(
    [
      stick_to_range(-ly, *config.ranges["lin_vel_x"]),
      stick_to_range(-lx, *config.ranges["lin_vel_y"]),
      stick_to_range(-rx, *config.ranges["ang_vel_z"]),
    ]
  )
  down = any(c.button(BUTTON_LOWER) >= PRESSED for c in (left, right))
  up = any(c.button(BUTTON_UPPER) >= PRESSED for c in (left, right))
  return Targets(
    velocity=velocity,
    head=map_head(frame, calib, config),
    hands=hands.reshape(HAND_KEYPOINTS_SIZE),
    height_rate=config.height_rate * (float(up) - float(down)),
    deadman=any(c.button(BUTTON_SQUEEZE) >= PRESSED for c in (left, right)),
  )


def calibration_gesture(frame: XrFrame) -> bool:
  """Both thumbsticks pressed: the in-headset way to ask for calibration."""
  return all(c is not None and c.button(BUTTON_STICK) >= PRESSED for c in (frame.left, frame.right))


# Shaping.


def low_pass_rate_limit(
  current: np.ndarray, target: np.ndarray, dt: float, tau: float, max_rate: float
) -> np.ndarray:
  """One step of a first-order low pass (time constant tau) whose change is at most
  max_rate * dt per element."""
  alpha = 1.0 - math.exp(-dt / tau) if tau > 0.0 else 1.0
  step = alpha * (np.asarray(target) - current)
  limit = max_rate * dt
  return current + np.clip(step, -limit, limit)


class CommandShaper:
  """Smooths, rate-limits and clips targets into commands; holds on `None` (no fresh input,
  dead-man released): zero velocity at once, the base height, head and hands where they are."""

  def __init__(self, config: TeleopConfig) -> None:
    self.config = config
    self.velocity = np.zeros(3)
    self.height = config.initial_height
    self.height_target = self.height
    self.head = config.neutral_head.copy()
    self.hands = config.neutral_hand_keypoints.copy()

  def step(self, dt: float, targets: Targets | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advance by dt (s); returns (loco (4,), head, hands (18,))."""
    cfg = self.config
    dt = float(np.clip(dt, 0.0, 0.1))
    lo_h, hi_h = cfg.ranges["base_height"]
    if targets is None:
      self.velocity = np.zeros(3)
      self.height_target = self.height
    else:
      if targets.height is not None:
        self.height_target = targets.height
      else:
        self.height_target += targets.height_rate * dt
      self.height_target = float(np.clip(self.height_target, lo_h, hi_h))
      tau, rate = cfg.tau, cfg.max_rate
      v, goal = self.velocity, targets.velocity
      v[:2] = low_pass_rate_limit(v[:2], goal[:2], dt, tau["velocity"], rate["velocity"])
      v[2:] = low_pass_rate_limit(v[2:], goal[2:], dt, tau["velocity"], rate["yaw"])
      self.height = float(
        low_pass_rate_limit(
          np.array(self.height), np.array(self.height_target), dt, tau["height"], rate["height"]
        )
      )
      if len(self.head):
        self.head = low_pass_rate_limit(self.head, targets.head, dt, tau["head"], rate["head"])
      self.hands = low_pass_rate_limit(self.hands, targets.hands, dt, tau["hands"], rate["hands"])
    limits = [cfg.ranges[name] for name in LOCO_FIELDS[:3]]
    self.velocity = np.clip(self.velocity, [lo for lo, _ in limits], [hi for _, hi in limits])
    self.height = float(np.clip(self.height, lo_h, hi_h))
    if len(self.head):
      self.head = np.clip(self.head, cfg.head_limits[:, 0], cfg.head_limits[:, 1])
    loco = np.array([*self.velocity, self.height])
    return loco, self.head.copy(), self.hands.copy()
