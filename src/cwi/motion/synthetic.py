"""Procedural, human-like motions in the canonical `HumanMotion` format (no mocap needed).

Used for the default run on a machine without mocap data and for tests. Every clip is labelled
`source["format"] == "synthetic"` and is deterministic from its `seed` and parameters.

How the clips are made: a canonical adult skeleton (`human_skeleton`, T-pose rest facing +X, Z up,
feet on z = 0) is posed with local joint rotations and run through `chain_forward_kinematics`, so
`rotations` and `positions` agree exactly: for a joint j with child c,
`R[t, j] @ (rest[c] - rest[j]) == positions[t, c] - positions[t, j]`. Legs with planted feet and
reaching arms are posed with a small analytic two-bone IK (`_two_bone_ik`), which lands the ankle
(or wrist) exactly on its target; for walking, the pelvis height is chosen so every target is in
reach, which is what keeps the stance feet from sliding.

Generators: `walk` (forward, backward, sideways, turning), `squat`, `upper_body` (random gestures
on standing legs) and `synthetic_corpus` (a small varied set of all three). `foot_contacts` tells
which foot joints are planted in each frame of a clip made here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cwi.geometry import axis_angle_matrix, matrix_to_wxyz, rot_x, rot_y, rot_z
from cwi.motion.human import CANONICAL_JOINTS, SIDES, HumanMotion, canonical_parents
from cwi.motion.kinematics import chain_forward_kinematics

DEFAULT_HEIGHT_M = 1.70
DEFAULT_FPS = 50.0
_GRAVITY = 9.81
_MAX_REACH = 0.995
"""Fraction of the leg length a leg may stretch to: a knee never locks fully straight (~10° bend),
which keeps the knee angle a smooth function of the hip-ankle distance."""

# Rest joint positions as fractions of body height for the left side (x forward, y left, z up; the
# right side mirrors y). From common anthropometric tables (Drillis & Contini, as in Winter's
# "Biomechanics and Motor Control of Human Movement"): hip joint at 0.53 H, knee 0.285 H, ankle
# 0.047 H (~8 cm at 1.70 m), shoulder joint 0.815 H; the arm span comes out ~1.05 H. Legs and arms
# are straight lines in the rest pose (the IK below relies on it).
_REST_FRACTIONS: dict[str, tuple[float, float, float]] = {
  "pelvis": (0.0, 0.0, 0.555),
  "hip": (0.0, 0.052, 0.530),
  "knee": (0.0, 0.052, 0.285),
  "ankle": (0.0, 0.052, 0.047),
  "toe": (0.075, 0.052, 0.018),
  "spine": (0.0, 0.0, 0.625),
  "chest": (0.0, 0.0, 0.720),
  "neck": (0.0, 0.0, 0.830),
  "head": (0.0, 0.0, 0.875),
  "collar": (0.0, 0.025, 0.800),
  "shoulder": (0.0, 0.105, 0.815),
  "elbow": (0.0, 0.280, 0.815),
  "wrist": (0.0, 0.425, 0.815),
  "hand": (0.0, 0.480, 0.815),
}

_LEG_REST_DIR = np.array([0.0, 0.0, -1.0])
_KNEE_AXIS = np.array([0.0, 1.0, 0.0])
"""Knee flexion is a positive rotation about the thigh's +Y (left) axis: the shank swings back."""
_ARM_REST_DIR = {"left": np.array([0.0, 1.0, 0.0]), "right": np.array([0.0, -1.0, 0.0])}
_ELBOW_AXIS = {"left": np.array([0.0, 0.0, -1.0]), "right": np.array([0.0, 0.0, 1.0])}
"""Elbow flexion axes in the T-pose (palms down, forearm pronated): flexion swings the forearm
toward +X, as it would from the anatomical palms-forward pose."""
_SIDE_SIGN = {"left": 1.0, "right": -1.0}


# ----------------------------------------------------------------------------------------------
# Skeleton


@dataclass(frozen=True)
class Skeleton:
  """The canonical synthetic human: all `CANONICAL_JOINTS`, rest pose in canonical axes."""

  height_m: float
  joint_names: tuple[str, ...]
  parents: tuple[int, ...]
  rest_positions: np.ndarray
  """(J, 3) rest (T-pose) joint positions, metres, Z up, facing +X, feet on z = 0."""

  def index(self, joint: str) -> int:
    return self.joint_names.index(joint)

  def rest(self, joint: str) -> np.ndarray:
    return self.rest_positions[self.index(joint)]

  def bone(self, parent: str, child: str) -> float:
    return float(np.linalg.norm(self.rest(child) - self.rest(parent)))

  @property
  def offsets(self) -> np.ndarray:
    """(J, 3) rest offset of each joint from its parent (the root's: its rest position)."""
    offsets = self.rest_positions.copy()
    for j, parent in enumerate(self.parents):
      if parent >= 0:
        offsets[j] -= self.rest_positions[parent]
    return offsets


def human_skeleton(height_m: float = DEFAULT_HEIGHT_M) -> Skeleton:
  """An adult of `height_m` in T-pose (arms along ±Y, palms down), facing +X, feet on z = 0."""
  if not (math.isfinite(height_m) and 1.0 <= height_m <= 2.5):
    raise ValueError(f"height_m must be a human height in metres (1.0 to 2.5), got {height_m}")
  rest = []
  for name in CANONICAL_JOINTS:
    side, _, part = name.partition("_")
    if side in SIDES:
      x, y, z = _REST_FRACTIONS[part]
      rest.append((x, _SIDE_SIGN[side] * y, z))
    else:
      rest.append(_REST_FRACTIONS[name])
  return Skeleton(
    height_m=float(height_m),
    joint_names=CANONICAL_JOINTS,
    parents=canonical_parents(CANONICAL_JOINTS),
    rest_positions=np.asarray(rest, dtype=float) * height_m,
  )


# ----------------------------------------------------------------------------------------------
# Rotation and curve helpers (vectorised over frames)


def _unit(v: np.ndarray) -> np.ndarray:
  return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _smoothstep(x: np.ndarray) -> np.ndarray:
  """Quintic 0 -> 1 on [0, 1] with zero first and second derivatives at both ends (C2 blends)."""
  x = np.clip(x, 0.0, 1.0)
  return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _bump(x: np.ndarray) -> np.ndarray:
  """0 -> 1 -> 0 on [0, 1], peak at 0.5, zero first and second derivatives at both ends."""
  x = np.clip(x, 0.0, 1.0)
  return 64.0 * (x * (1.0 - x)) ** 3


def _softmin(values: list[np.ndarray], width: float) -> np.ndarray:
  """Smooth minimum that never exceeds the true minimum (log-sum-exp), so a bound stays a bound."""
  stacked = np.stack(values)
  low = stacked.min(axis=0)
  return low - width * np.log(np.exp(-(stacked - low) / width).sum(axis=0))


def _times(duration_s: float, fps: float) -> np.ndarray:
  if not (math.isfinite(fps) and fps > 0):
    raise ValueError(f"fps must be positive, got {fps}")
  if not (math.isfinite(duration_s) and duration_s * fps >= 1):
    raise ValueError(f"duration_s must give at least 2 frames at {fps} fps, got {duration_s}")
  return np.arange(round(duration_s * fps) + 1) / fps


# ----------------------------------------------------------------------------------------------
# Posing: local rotations on the skeleton, FK, IK


class _Rig:
  """Per-frame local rotations and root position of the skeleton; `fk` poses it."""

  def __init__(self, skeleton: Skeleton, num_frames: int) -> None:
    self.skeleton = skeleton
    self.local = np.tile(np.eye(3), (num_frames, len(skeleton.joint_names), 1, 1))
    self.root = np.tile(skeleton.rest("pelvis"), (num_frames, 1))

  def set(self, joint: str, rotation: np.ndarray) -> None:
    self.local[:, self.skeleton.index(joint)] = rotation

  def fk(self) -> tuple[np.ndarray, np.ndarray]:
    """Global positions (T, J, 3) and rotations (T, J, 3, 3) relative to the rest pose."""
    offsets = self.skeleton.offsets
    translations = np.broadcast_to(offsets, (len(self.root), *offsets.shape)).copy()
    translations[:, 0] = self.root
    return chain_forward_kinematics(self.skeleton.parents, translations, self.local)


def _two_bone_ik(
  root: np.ndarray,
  target: np.ndarray,
  pole: np.ndarray,
  rest_dir: np.ndarray,
  hinge: np.ndarray,
  upper_len: float,
  lower_len: float,
) -> tuple[np.ndarray, np.ndarray]:
  """Global rotation (T, 3, 3) of the upper bone and hinge angle (T,) of a two-bone limb.

  The limb is straight along `rest_dir` in the rest pose; the middle joint is a hinge about
  `hinge` (perpendicular to `rest_dir`, in the upper bone's frame). The end lands exactly on
  `target` when it is in reach (else at the nearest reachable distance, same direction) and the
  middle joint (knee, elbow) bulges toward `pole`, a world direction.
  """
  d = target - root
  dist = np.linalg.norm(d, axis=-1)
  reach = np.clip(dist, abs(upper_len - lower_len) + 1e-6, (upper_len + lower_len) * (1 - 1e-9))
  cos_inner = (upper_len**2 + lower_len**2 - reach**2) / (2 * upper_len * lower_len)
  bend = math.pi - np.arccos(np.clip(cos_inner, -1.0, 1.0))
  # The same geometry in the upper bone's rest frame: the root-to-end line and, perpendicular to
  # it in the limb plane, the side the middle joint is on.
  lower_dir = axis_angle_matrix(hinge, bend) @ rest_dir
  local_line = _unit(upper_len * rest_dir + lower_len * lower_dir)
  local_side = _unit(np.cross(local_line, hinge))
  local_frame = np.stack([local_line, local_side, np.cross(local_line, local_side)], axis=-1)
  world_line = d / np.maximum(dist, 1e-9)[:, None]
  side = pole - np.sum(pole * world_line, axis=-1, keepdims=True) * world_line
  world_side = _unit(side)
  world_frame = np.stack([world_line, world_side, np.cross(world_line, world_side)], axis=-1)
  return world_frame @ np.swapaxes(local_frame, -1, -2), bend


def _pose_leg(
  rig: _Rig,
  rotations: np.ndarray,
  positions: np.ndarray,
  side: str,
  ankle_target: np.ndarray,
  foot_rotation: np.ndarray,
  toe_rotation: np.ndarray,
) -> None:
  """Set hip, knee, ankle, toe so the ankle is at `ankle_target` and the foot and toe segments
  have the given global rotations; the knee points along the foot's heading.

  `positions`/`rotations` come from an FK pass in which the pelvis is already final."""
  sk = rig.skeleton
  hip, knee, ankle, toe = (f"{side}_{p}" for p in ("hip", "knee", "ankle", "toe"))
  foot_forward = foot_rotation[:, :, 0] * np.array([1.0, 1.0, 0.0])  # heading, ignoring pitch
  upper, bend = _two_bone_ik(
    positions[:, sk.index(hip)],
    ankle_target,
    foot_forward,
    _LEG_REST_DIR,
    _KNEE_AXIS,
    sk.bone(hip, knee),
    sk.bone(knee, ankle),
  )
  knee_local = axis_angle_matrix(_KNEE_AXIS, bend)
  pelvis_rot = rotations[:, sk.index("pelvis")]
  rig.set(hip, np.swapaxes(pelvis_rot, -1, -2) @ upper)
  rig.set(knee, knee_local)
  rig.set(ankle, np.swapaxes(upper @ knee_local, -1, -2) @ foot_rotation)
  rig.set(toe, np.swapaxes(foot_rotation, -1, -2) @ toe_rotation)


def _pose_arm(
  rig: _Rig,
  rotations: np.ndarray,
  positions: np.ndarray,
  side: str,
  wrist_target: np.ndarray,
  pole: np.ndarray,
  wrist_local: np.ndarray,
) -> None:
  """Set shoulder and elbow so the wrist is at `wrist_target` with the elbow toward `pole`."""
  sk = rig.skeleton
  shoulder, elbow, wrist = (f"{side}_{p}" for p in ("shoulder", "elbow", "wrist"))
  upper, bend = _two_bone_ik(
    positions[:, sk.index(shoulder)],
    wrist_target,
    pole,
    _ARM_REST_DIR[side],
    _ELBOW_AXIS[side],
    sk.bone(shoulder, elbow),
    sk.bone(elbow, wrist),
  )
  collar_rot = rotations[:, sk.index(f"{side}_collar")]
  rig.set(shoulder, np.swapaxes(collar_rot, -1, -2) @ upper)
  rig.set(elbow, axis_angle_matrix(_ELBOW_AXIS[side], bend))
  rig.set(wrist, wrist_local)


def _hanging_arm(
  side: str, flexion: np.ndarray, elbow: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
  """Local shoulder and elbow rotations of an arm hanging ~6° out from the body, flexed forward
  by `flexion` (rad, about the chest's lateral axis) with elbow bend `elbow` (rad)."""
  sign = _SIDE_SIGN[side]
  shoulder = rot_y(-flexion) @ rot_x(-sign * math.radians(84.0))
  return shoulder, axis_angle_matrix(_ELBOW_AXIS[side], elbow)


def _finish(rig: _Rig, fps: float, source: dict[str, str | float | int]) -> HumanMotion:
  positions, rotations = rig.fk()
  sk = rig.skeleton
  return HumanMotion(
    fps=float(fps),
    joint_names=sk.joint_names,
    positions=positions,
    rotations=matrix_to_wxyz(rotations),
    rest_positions=sk.rest_positions.copy(),
    source=source,
  ).validate()


def _source(generator: str, seed: int, **params: float | int | str) -> dict[str, str | float | int]:
  return {
    "format": "synthetic",
    "name": f"synthetic_{generator}_{seed:03d}",
    "generator": generator,
    "seed": int(seed),
    **params,
  }


def _check_seed(seed: int) -> None:
  if not isinstance(seed, (int, np.integer)) or seed < 0:
    raise ValueError(f"seed must be a non-negative integer, got {seed!r}")


# ----------------------------------------------------------------------------------------------
# Walking


@dataclass(frozen=True)
class _GaitTiming:
  """When each foot is down. A foot's phase u in [0, 1) starts at touchdown (foot lands flat):
  flat on [0, flat) (ankle and toe planted), heel rising about the planted toe on
  [flat, flat + roll), swing after. The right foot runs half a stride behind the left."""

  stride_s: float
  phase0: float
  """Left-foot phase at t = 0."""
  flat: float
  roll: float

  def phase(self, t: np.ndarray, side: str) -> np.ndarray:
    u = t / self.stride_s + self.phase0 - (0.5 if side == "right" else 0.0)
    return u - np.floor(u)

  def touchdowns(self, side: str, t_end: float) -> np.ndarray:
    """Touchdown times of one foot, from before t = -stride to after t_end + stride."""
    offset = self.phase0 - (0.5 if side == "right" else 0.0)
    k = np.arange(-2, math.ceil(t_end / self.stride_s) + 4)
    return (k - offset) * self.stride_s

  @staticmethod
  def from_source(source: dict[str, str | float | int]) -> _GaitTiming:
    return _GaitTiming(
      stride_s=2.0 / float(source["step_frequency"]),
      phase0=float(source["phase0"]),
      flat=float(source["flat_fraction"]),
      roll=float(source["roll_fraction"]),
    )


def _heading_path(
  t: np.ndarray, forward: float, lateral: float, yaw_rate: float
) -> tuple[np.ndarray, np.ndarray]:
  """Ground point (T, 2) and heading (T,) of a body moving at constant speed in its own frame
  (`forward` along the heading, `lateral` to its left) while turning at `yaw_rate`; starts at the
  origin facing +X. Closed form of the integral of Rz(yaw_rate t) (forward, lateral)."""
  heading = yaw_rate * t
  if abs(yaw_rate) < 1e-9:
    return np.stack([forward * t, lateral * t], axis=-1), heading
  s, c = np.sin(heading), np.cos(heading)
  x = (forward * s + lateral * (c - 1.0)) / yaw_rate
  y = (forward * (1.0 - c) + lateral * s) / yaw_rate
  return np.stack([x, y], axis=-1), heading


def _foot_track(
  t: np.ndarray,
  touchdowns: np.ndarray,
  toe_xy: np.ndarray,
  yaws: np.ndarray,
  gait: _GaitTiming,
  toe_z: float,
  clearance: float,
  max_pitch: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """Toe position (T, 3), foot yaw (T,) and foot pitch (T,) of one foot.

  The foot is described by its toe (ball) point: planted from touchdown through heel-off, so the
  toe never slides, and lifted along a bump in swing, so neither the toe nor the ankle (which
  sits above it for any pitch used here) goes below its rest height."""
  k = np.searchsorted(touchdowns, t, side="right") - 1
  u = (t - touchdowns[k]) / gait.stride_s
  lift = gait.flat + gait.roll
  roll = _smoothstep((u - gait.flat) / max(gait.roll, 1e-9)) if gait.roll > 0 else np.zeros_like(u)
  swing = np.clip((u - lift) / (1.0 - lift), 0.0, 1.0)
  s = _smoothstep(swing)
  toe = np.empty((len(t), 3))
  toe[:, :2] = toe_xy[k] + (toe_xy[k + 1] - toe_xy[k]) * s[:, None]
  toe[:, 2] = toe_z + clearance * _bump(swing)
  yaw = yaws[k] + (yaws[k + 1] - yaws[k]) * s
  pitch = max_pitch * np.where(u < lift, roll, 1.0 - s)
  return toe, yaw, pitch


def walk(
  duration_s: float = 6.0,
  speed_mps: float = 1.2,
  yaw_rate: float = 0.0,
  step_frequency: float | None = None,
  seed: int = 0,
  fps: float = DEFAULT_FPS,
  *,
  lateral_mps: float = 0.0,
  height_m: float = DEFAULT_HEIGHT_M,
) -> HumanMotion:
  """A procedural steady gait: the pelvis moves at `speed_mps` along its heading (negative:
  backward) and `lateral_mps` to its left while turning at `yaw_rate` (rad/s, positive: left),
  with bob, sway, list and pelvic rotation; feet alternate with planted, non-sliding stance feet
  (heel-off about the planted toe when walking forward), swing feet clear the ground, arms swing
  opposite to the legs. `step_frequency` is steps per second (both feet; default from speed and
  height, ~1.9 at 1.2 m/s). Starts facing +X at the origin, mid-stride at a seed-drawn phase."""
  _check_seed(seed)
  sk = human_skeleton(height_m)
  scale = height_m / DEFAULT_HEIGHT_M
  rng = np.random.default_rng(seed)
  t = _times(duration_s, fps)
  speed = math.hypot(speed_mps, lateral_mps)
  if step_frequency is None:
    # Cadence grows with speed and falls with leg length (dynamic similarity: f ~ 1/sqrt(leg)).
    step_frequency = (1.25 + 0.55 * min(speed, 2.5)) / math.sqrt(scale)
  if not (0.5 <= step_frequency <= 4.0):
    raise ValueError(f"step_frequency must be 0.5 to 4 steps/s, got {step_frequency}")
  # Heel-off about the toe belongs to forward walking; backward and sideways steps stay flat.
  forwardness = float(np.clip((speed_mps - 0.1) / 0.5, 0.0, 1.0))
  stride = 2.0 / step_frequency
  gait = _GaitTiming(
    stride_s=stride,
    phase0=float(rng.uniform()),
    flat=0.6 - 0.25 * forwardness,
    roll=0.25 * forwardness,
  )
  arm_gain = rng.uniform(0.85, 1.15)
  toe_out = math.radians(rng.uniform(3.0, 8.0))
  sway_gain = rng.uniform(0.8, 1.2)
  clearance = rng.uniform(0.05, 0.07) * scale
  lean = math.radians(rng.uniform(2.0, 4.0)) + 0.03 * speed_mps
  # Stance width: a little narrower than the hips, wider when stepping sideways so the feet keep
  # apart when one steps toward the other.
  half_width = 0.8 * sk.rest("left_hip")[1] + 0.25 * abs(lateral_mps) * stride
  ankle_rest = sk.rest("left_ankle")
  toe_offset = sk.rest("left_toe") - ankle_rest
  # When (as a fraction of the stride after touchdown) the planted foot is right below its hip's
  # nominal spot: mid-stance for flat steps; earlier with heel-off, which lets the leg reach
  # further back. Tuned so the front leg at touchdown and the back leg at toe-off are about equally
  # stretched, which keeps the pelvis bob human-like (~4 cm at 1.2 m/s).
  ref = 0.3 - 0.08 * forwardness

  ground, heading = _heading_path(t, speed_mps, lateral_mps, yaw_rate)
  u_left = gait.phase(t, "left")
  rig = _Rig(sk, len(t))

  # Pelvis: heading plus pelvic rotation (the swinging side's hip goes forward), list (the swing
  # side drops), forward lean, and a lean into turns.
  fwd = float(np.clip(speed_mps / 1.3, -1.0, 1.0))
  pelvic_yaw = -math.radians(5.0) * fwd * np.cos(2 * math.pi * u_left)
  pelvic_list = math.radians(4.0) * min(speed, 1.0) * np.sin(2 * math.pi * (u_left - 0.05))
  turn_lean = -0.5 * math.atan(speed_mps * yaw_rate / _GRAVITY)
  pelvis_rot = (
    rot_z(heading + pelvic_yaw)
    @ rot_y(np.full_like(t, 0.6 * lean))
    @ rot_x(pelvic_list + turn_lean)
  )
  rig.set("pelvis", pelvis_rot)
  sway = sway_gain * 0.025 * scale * np.sin(2 * math.pi * (u_left - 0.05))
  left_dir = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
  rig.root[:, :2] = ground + sway[:, None] * left_dir

  # Torso counter-rotates against the pelvis and keeps the head level and facing the heading.
  rig.set(
    "spine",
    rot_z(-0.6 * pelvic_yaw) @ rot_y(np.full_like(t, 0.2 * lean)) @ rot_x(-0.5 * pelvic_list),
  )
  rig.set(
    "chest",
    rot_z(-0.8 * pelvic_yaw) @ rot_y(np.full_like(t, 0.2 * lean)) @ rot_x(-0.5 * pelvic_list),
  )
  rig.set("neck", rot_z(0.4 * pelvic_yaw) @ rot_y(np.full_like(t, -0.7 * lean)) @ rot_x(-turn_lean))

  # Arms swing opposite to the legs: the right arm is forward when the left foot lands.
  amplitude = arm_gain * float(np.clip(0.22 * speed_mps, -0.3, 0.3))
  swing = amplitude * np.cos(2 * math.pi * (u_left - 0.03))
  for side, flexion in (("left", -0.03 - swing), ("right", -0.03 + swing)):
    shoulder, elbow = _hanging_arm(side, flexion, 0.35 + 0.6 * np.maximum(flexion, 0.0))
    rig.set(f"{side}_shoulder", shoulder)
    rig.set(f"{side}_elbow", elbow)

  # Footsteps: each stance foot is put below its nominal spot beside the path at its reference time.
  feet = {}
  for side in SIDES:
    sign = _SIDE_SIGN[side]
    touchdowns = gait.touchdowns(side, float(t[-1]))
    t_ref = touchdowns + ref * stride
    ground_ref, heading_ref = _heading_path(t_ref, speed_mps, lateral_mps, yaw_rate)
    left_ref = np.stack([-np.sin(heading_ref), np.cos(heading_ref)], axis=-1)
    yaws = heading_ref + sign * toe_out
    ankle_xy = ground_ref + sign * half_width * left_ref
    toe_xy = ankle_xy + (rot_z(yaws) @ toe_offset)[:, :2]
    toe, yaw, pitch = _foot_track(
      t,
      touchdowns,
      toe_xy,
      yaws,
      gait,
      float(sk.rest("left_toe")[2]),
      clearance,
      math.radians(50.0) * forwardness,
    )
    foot_rot = rot_z(yaw) @ rot_y(pitch)
    feet[side] = (toe - foot_rot @ toe_offset, foot_rot, rot_z(yaw))

  # Pelvis height: a nominal bob (highest in mid-stance), lowered smoothly wherever a leg could
  # not otherwise reach its ankle target, so the IK lands every planted foot exactly.
  rig.root[:, 2] = 0.0
  positions, _ = rig.fk()
  leg = _MAX_REACH * (sk.bone("left_hip", "left_knee") + sk.bone("left_knee", "left_ankle"))
  bounds = []
  for side, (ankle, _, _) in feet.items():
    hip = positions[:, sk.index(f"{side}_hip")]
    horizontal = np.linalg.norm(ankle[:, :2] - hip[:, :2], axis=-1)
    if np.any(horizontal > 0.9 * leg):
      raise ValueError(
        f"walk: speed {speed:.2f} m/s is too fast for {step_frequency:.2f} steps/s "
        f"(a stride the legs cannot span); raise step_frequency or lower the speed"
      )
    bounds.append(ankle[:, 2] - hip[:, 2] + np.sqrt(leg**2 - horizontal**2))
  pelvis_z = sk.rest("pelvis")[2]
  nominal = pelvis_z - 0.012 * scale + 0.01 * scale * np.cos(4 * math.pi * (u_left - 0.3))
  rig.root[:, 2] = _softmin([nominal, *bounds], 0.008 * scale)

  positions, rotations = rig.fk()
  for side, (ankle, foot_rot, toe_rot) in feet.items():
    _pose_leg(rig, rotations, positions, side, ankle, foot_rot, toe_rot)
  source = _source(
    "walk",
    seed,
    duration_s=float(duration_s),
    speed_mps=float(speed_mps),
    lateral_mps=float(lateral_mps),
    yaw_rate=float(yaw_rate),
    step_frequency=float(step_frequency),
    height_m=float(height_m),
    phase0=gait.phase0,
    flat_fraction=gait.flat,
    roll_fraction=gait.roll,
  )
  return _finish(rig, fps, source)


# ----------------------------------------------------------------------------------------------
# Squat


def _standing_feet(
  sk: Skeleton, half_width: float, toe_out: float, num_frames: int
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
  """Fixed flat feet: ankle at rest height `half_width` from the midline, toes turned out."""
  feet = {}
  for side in SIDES:
    sign = _SIDE_SIGN[side]
    ankle = sk.rest(f"{side}_ankle").copy()
    ankle[1] = sign * half_width
    rot = rot_z(np.full(num_frames, sign * toe_out))
    feet[side] = (np.tile(ankle, (num_frames, 1)), rot, rot)
  return feet


def _standing_drop(sk: Skeleton, half_width: float) -> float:
  """How far the pelvis must sit below its rest height for legs spread to `half_width` to reach
  the ground with knees just short of straight."""
  leg = _MAX_REACH * (sk.bone("left_hip", "left_knee") + sk.bone("left_knee", "left_ankle"))
  spread = half_width - sk.rest("left_hip")[1]
  rest_leg = sk.rest("left_hip")[2] - sk.rest("left_ankle")[2]
  return rest_leg - math.sqrt(leg**2 - spread**2) + 0.003 * sk.height_m


def squat(
  duration_s: float = 6.0,
  depth_m: float = 0.35,
  period_s: float = 3.0,
  seed: int = 0,
  fps: float = DEFAULT_FPS,
  *,
  height_m: float = DEFAULT_HEIGHT_M,
) -> HumanMotion:
  """Repeated squats: feet flat and fixed about shoulder width apart, the pelvis drops by
  `depth_m` below its standing height (cosine profile, deepest at period_s / 2 + k period_s),
  hips go back, the torso leans forward to keep balance and the arms reach forward."""
  _check_seed(seed)
  sk = human_skeleton(height_m)
  scale = height_m / DEFAULT_HEIGHT_M
  rng = np.random.default_rng(seed)
  t = _times(duration_s, fps)
  thigh = sk.bone("left_hip", "left_knee")
  shank = sk.bone("left_knee", "left_ankle")
  half_width = rng.uniform(0.13, 0.16) * scale
  toe_out = math.radians(rng.uniform(8.0, 15.0))
  shank_share = rng.uniform(0.45, 0.55)
  lean_gain = rng.uniform(0.5, 0.6)
  reach = rng.uniform(0.6, 1.0)
  stand_drop = _standing_drop(sk, half_width)
  spread = half_width - sk.rest("left_hip")[1]
  if not (0.0 < depth_m <= 0.5 * thigh + 0.5 * shank):
    raise ValueError(f"depth_m must be positive and at most half the leg length, got {depth_m}")
  if period_s <= 0:
    raise ValueError(f"period_s must be positive, got {period_s}")

  drop = depth_m * 0.5 * (1.0 - np.cos(2 * math.pi * t / period_s))
  pelvis_z = sk.rest("pelvis")[2] - stand_drop - drop
  # Leg shape in its plane: the thigh tilts forward by phi and the shank by shank_share * phi;
  # solve phi for the hip height (monotonic in phi) by bisection, then the hip sits that far
  # behind the ankle. The pelvis tilt is drawn from phi, so iterate on the hip offset it causes.
  hip_offset = sk.rest("left_hip") - sk.rest("pelvis")
  pitch = np.zeros_like(t)
  for _ in range(3):
    hip_z = pelvis_z + (rot_y(pitch) @ hip_offset)[:, 2] - sk.rest("left_ankle")[2]
    in_plane = np.sqrt(hip_z**2 + spread**2)
    lo, hi = np.zeros_like(t), np.full_like(t, math.radians(120.0))
    for _ in range(50):
      mid = 0.5 * (lo + hi)
      too_high = shank * np.cos(shank_share * mid) + thigh * np.cos(mid) > in_plane
      lo, hi = np.where(too_high, mid, lo), np.where(too_high, hi, mid)
    phi = 0.5 * (lo + hi)
    pitch = 0.5 * lean_gain * phi
  hip_x = shank * np.sin(shank_share * phi) - thigh * np.sin(phi)
  rig = _Rig(sk, len(t))
  pelvis_rot = rot_y(pitch)
  rig.set("pelvis", pelvis_rot)
  rig.root[:, 0] = sk.rest("left_ankle")[0] + hip_x - (pelvis_rot @ hip_offset)[:, 0]
  rig.root[:, 1] = 0.0
  rig.root[:, 2] = pelvis_z
  torso = 0.25 * lean_gain * phi
  rig.set("spine", rot_y(torso))
  rig.set("chest", rot_y(torso))
  rig.set("neck", rot_y(-0.8 * lean_gain * phi))  # keep the gaze forward
  # Arms: from hanging toward horizontal-forward in the world as the squat deepens.
  depth_share = drop / depth_m
  flexion = reach * depth_share * (0.5 * math.pi + 2 * torso + pitch) + 0.05
  for side in SIDES:
    shoulder, elbow = _hanging_arm(side, flexion, 0.25 + 0.1 * depth_share)
    rig.set(f"{side}_shoulder", shoulder)
    rig.set(f"{side}_elbow", elbow)

  positions, rotations = rig.fk()
  for side, (ankle, foot_rot, toe_rot) in _standing_feet(sk, half_width, toe_out, len(t)).items():
    _pose_leg(rig, rotations, positions, side, ankle, foot_rot, toe_rot)
  source = _source(
    "squat",
    seed,
    duration_s=float(duration_s),
    depth_m=float(depth_m),
    period_s=float(period_s),
    height_m=float(height_m),
  )
  return _finish(rig, fps, source)


# ----------------------------------------------------------------------------------------------
# Upper-body gestures on standing legs

_GESTURES = ("wave", "reach", "circles", "clap", "torso")


@dataclass
class _Channels:
  """What the gestures drive. Gestures never overlap in time, so each arm follows at most one
  gesture's target at a time, blended in from the neutral pose by that gesture's envelope;
  torso and head angles are envelope-weighted sums."""

  wrist_target: dict[str, np.ndarray]
  """Per side (T, 3): the active gesture's wrist target minus the shoulder, chest frame."""
  wrist_weight: dict[str, np.ndarray]
  """Per side (T,): how far the arm is blended from neutral toward `wrist_target`, 0 to 1."""
  wrist_angles: dict[str, np.ndarray]
  """Per side (T, 2): wrist flexion and deviation (rad)."""
  torso: np.ndarray
  """(T, 3): torso yaw, forward bend, side bend (rad), split between spine and chest."""
  head: np.ndarray
  """(T, 2): head yaw and pitch (rad)."""


def _slerp_dirs(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
  """Unit directions turned from `a` toward `b` (T, 3) by the fraction `w` (T,) of their angle,
  at a steady angular rate (a normalised lerp would whip through the middle of wide turns)."""
  angle = np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))
  small = angle < 1e-6
  sin = np.where(small, 1.0, np.sin(angle))
  wa = np.where(small, 1.0 - w, np.sin((1.0 - w) * angle) / sin)
  wb = np.where(small, w, np.sin(w * angle) / sin)
  return _unit(wa[:, None] * a + wb[:, None] * b)


def _gesture(
  kind: str, tau: np.ndarray, rng: np.random.Generator, sk: Skeleton
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray, np.ndarray]:
  """One gesture in local time `tau`: wrist targets for the arms it moves (relative to the
  shoulder, chest frame), wrist angles, torso and head angles. All smooth in `tau`."""
  scale = sk.height_m / DEFAULT_HEIGHT_M
  arm = sk.bone("left_shoulder", "left_elbow") + sk.bone("left_elbow", "left_wrist")
  shoulder_y = sk.rest("left_shoulder")[1]
  zeros2 = np.zeros((len(tau), 2))
  torso, head = np.zeros((len(tau), 3)), zeros2.copy()
  targets: dict[str, np.ndarray] = {}
  angles: dict[str, np.ndarray] = {}
  if kind == "wave":
    side = str(rng.choice(SIDES))
    sign = _SIDE_SIGN[side]
    freq = rng.uniform(1.5, 2.5)
    wag = np.sin(2 * math.pi * freq * tau)
    base = np.array([0.12, sign * 0.24, rng.uniform(0.22, 0.32)]) * scale
    targets[side] = base + np.outer(wag, [0.0, sign * 0.06 * scale, 0.0])
    angles[side] = np.stack(
      [np.full_like(tau, -0.2), 0.3 * np.sin(2 * math.pi * freq * tau + 0.5)], -1
    )
    head[:, 0] = sign * rng.uniform(0.1, 0.3)
  elif kind == "reach":
    sides = list(SIDES) if rng.uniform() < 0.4 else [str(rng.choice(SIDES))]
    for side in sides:
      sign = _SIDE_SIGN[side]
      azimuth = math.radians(rng.uniform(-30.0, 60.0))  # positive: toward the arm's own side
      elevation = math.radians(rng.uniform(-45.0, 55.0))
      direction = np.array(
        [
          math.cos(elevation) * math.cos(azimuth),
          sign * math.cos(elevation) * math.sin(azimuth),
          math.sin(elevation),
        ]
      )
      drift = 0.02 * scale * np.sin(2 * math.pi * rng.uniform(0.3, 0.8) * tau + rng.uniform(0, 6.3))
      targets[side] = rng.uniform(0.6, 0.92) * arm * direction + np.outer(drift, [0.0, 0.0, 1.0])
      angles[side] = np.tile([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2)], (len(tau), 1))
      head[:, 0] += 0.5 * sign * azimuth / len(sides)
      head[:, 1] += -0.4 * elevation / len(sides)
      torso[:, 0] += 0.3 * sign * azimuth / len(sides)
      torso[:, 1] += max(0.0, -0.5 * elevation) / len(sides)  # bend toward low targets
  elif kind == "circles":
    cone = math.radians(rng.uniform(15.0, 25.0))
    turns = 2 * math.pi * rng.uniform(0.5, 0.9) * rng.choice([-1.0, 1.0]) * tau
    for side in SIDES:
      sign = _SIDE_SIGN[side]
      axis = np.array([math.sin(0.2), sign * math.cos(0.2), 0.0])  # out to the side, a bit forward
      ring = np.outer(np.cos(turns), [1.0, 0.0, 0.0]) + np.outer(np.sin(turns), [0.0, 0.0, 1.0])
      ring -= np.outer(ring @ axis, axis)
      direction = math.cos(cone) * axis + math.sin(cone) * _unit(ring)
      targets[side] = 0.94 * arm * direction
      angles[side] = zeros2.copy()
  elif kind == "clap":
    freq = rng.uniform(1.5, 2.5)
    forward = rng.uniform(0.3, 0.4) * scale
    height = rng.uniform(-0.2, 0.0) * scale
    half_gap = (0.05 + 0.03 * (1.0 - np.cos(2 * math.pi * freq * tau))) * scale
    for side in SIDES:
      sign = _SIDE_SIGN[side]
      wrist = np.stack([np.full_like(tau, forward), sign * half_gap, np.full_like(tau, height)], -1)
      targets[side] = wrist - np.array([0.0, sign * shoulder_y, 0.0])
      angles[side] = np.tile([0.0, 0.3], (len(tau), 1))
    head[:, 1] = 0.2
  elif kind == "torso":
    freq = rng.uniform(0.2, 0.5)
    wave = np.sin(2 * math.pi * freq * tau)
    axis = int(rng.integers(3))
    amplitude = math.radians((rng.uniform(15, 30), rng.uniform(10, 25), rng.uniform(6, 14))[axis])
    # Bending forward goes one way (down and back up); twisting and side bending go both ways.
    torso[:, axis] = amplitude * (
      0.5 * (1.0 - np.cos(2 * math.pi * freq * tau)) if axis == 1 else wave
    )
    head[:, 0] = -0.5 * torso[:, 0]
  else:
    raise ValueError(f"unknown gesture {kind!r}; expected one of {_GESTURES}")
  return targets, angles, torso, head


def upper_body(
  duration_s: float = 12.0,
  seed: int = 0,
  fps: float = DEFAULT_FPS,
  *,
  gestures: tuple[str, ...] = _GESTURES,
  height_m: float = DEFAULT_HEIGHT_M,
) -> HumanMotion:
  """Standing with fixed feet and small weight shifts while the upper body makes gestures drawn
  at random from `gestures` (waving, reaching to random targets, arm circles, torso twist/bend,
  clapping-ish hands meeting), one after another with smooth blends. Defined in continuous time,
  so the same seed at another fps samples the same motion."""
  _check_seed(seed)
  unknown = [g for g in gestures if g not in _GESTURES]
  if unknown or not gestures:
    raise ValueError(f"gestures must be a non-empty subset of {_GESTURES}, got {gestures}")
  sk = human_skeleton(height_m)
  scale = height_m / DEFAULT_HEIGHT_M
  rng = np.random.default_rng(seed)
  t = _times(duration_s, fps)
  arm = sk.bone("left_shoulder", "left_elbow") + sk.bone("left_elbow", "left_wrist")

  neutral = {
    side: 0.97 * arm * _unit(np.array([0.12, _SIDE_SIGN[side] * 0.05, -1.0])) for side in SIDES
  }
  channels = _Channels(
    wrist_target={side: np.tile(neutral[side], (len(t), 1)) for side in SIDES},
    wrist_weight={side: np.zeros(len(t)) for side in SIDES},
    wrist_angles={side: np.zeros((len(t), 2)) for side in SIDES},
    torso=np.zeros((len(t), 3)),
    head=np.zeros((len(t), 2)),
  )
  sequence = []
  start = rng.uniform(0.2, 0.8)
  while start < t[-1]:
    kind = str(rng.choice(gestures))
    # Ramps of about a second: a hand travels up to ~0.8 m from hanging into a gesture, which at
    # human speeds (peak ~1.5 m/s) takes that long.
    length, ramp = rng.uniform(3.0, 5.0), rng.uniform(0.8, 1.2)
    tau = t - start
    envelope = _smoothstep(tau / ramp) * _smoothstep((length - tau) / ramp)
    targets, angles, torso, head = _gesture(kind, tau, rng, sk)
    for side in SIDES:
      if side in targets:
        active = envelope > 0
        channels.wrist_target[side][active] = targets[side][active]
        channels.wrist_weight[side][active] = envelope[active]
        channels.wrist_angles[side] += envelope[:, None] * angles[side]
    channels.torso += envelope[:, None] * torso
    channels.head += envelope[:, None] * head
    sequence.append(kind)
    start += length + rng.uniform(0.0, 0.6)

  # Idle layer: slow weight shift, a little pelvis turn, breathing, glances.
  def slow(amplitude: float, low: float, high: float) -> np.ndarray:
    return amplitude * np.sin(
      2 * math.pi * rng.uniform(low, high) * t + rng.uniform(0, 2 * math.pi)
    )

  shift = slow(0.012 * scale, 0.1, 0.25)
  rig = _Rig(sk, len(t))
  half_width = sk.rest("left_hip")[1]
  rig.root[:, 1] = shift
  rig.root[:, 2] = sk.rest("pelvis")[2] - _standing_drop(sk, half_width + 0.012 * scale)
  rig.set("pelvis", rot_z(slow(0.04, 0.05, 0.15)) @ rot_x(-1.5 * shift / sk.height_m))
  torso = channels.torso
  breathing = slow(0.01, 0.2, 0.3)
  rig.set("spine", rot_z(0.5 * torso[:, 0]) @ rot_y(0.5 * torso[:, 1]) @ rot_x(0.5 * torso[:, 2]))
  rig.set(
    "chest",
    rot_z(0.5 * torso[:, 0]) @ rot_y(0.5 * torso[:, 1] + breathing) @ rot_x(0.5 * torso[:, 2]),
  )
  head_yaw = channels.head[:, 0] + slow(0.1, 0.05, 0.2)
  head_pitch = channels.head[:, 1] + slow(0.05, 0.05, 0.2) - 0.6 * torso[:, 1]
  rig.set("neck", rot_z(head_yaw) @ rot_y(head_pitch) @ rot_x(-0.5 * torso[:, 2]))

  positions, rotations = rig.fk()
  for side in SIDES:
    sign = _SIDE_SIGN[side]
    # Direction and distance blend separately, so a wrist moving from hanging to overhead swings
    # around the shoulder instead of cutting in next to it (which would fold the elbow shut).
    target, weight = channels.wrist_target[side], channels.wrist_weight[side]
    neutral_dir = np.broadcast_to(_unit(neutral[side]), target.shape)
    dist = np.linalg.norm(neutral[side]) * (1 - weight) + np.linalg.norm(target, axis=-1) * weight
    offset = _slerp_dirs(neutral_dir, _unit(target), weight) * dist[:, None]
    collar_rot = rotations[:, sk.index(f"{side}_collar")]
    shoulder = positions[:, sk.index(f"{side}_shoulder")]
    # Elbows point back for a hanging arm and down/out for a raised one, as people hold them. The
    # pole is the one direction an arm must never point along (the elbow would flip about it):
    # mostly down, so that direction's opposite is nearly straight up, which no gesture reaches.
    pole = collar_rot @ np.array([-0.3, sign * 0.15, -1.0])
    wrist = shoulder + np.einsum("tab,tb->ta", collar_rot, offset)
    flex, deviation = channels.wrist_angles[side].T
    _pose_arm(
      rig, rotations, positions, side, wrist, pole, rot_x(-sign * flex) @ rot_z(-sign * deviation)
    )
  for side, (ankle, foot_rot, toe_rot) in _standing_feet(
    sk, half_width, math.radians(rng.uniform(3.0, 8.0)), len(t)
  ).items():
    _pose_leg(rig, rotations, positions, side, ankle, foot_rot, toe_rot)
  source = _source(
    "upper_body",
    seed,
    duration_s=float(duration_s),
    height_m=float(height_m),
    gestures=",".join(sequence),
  )
  return _finish(rig, fps, source)


# ----------------------------------------------------------------------------------------------
# Contacts and corpus


def foot_contacts(motion: HumanMotion) -> dict[str, np.ndarray]:
  """Which foot joints are planted (fixed in the world at their rest height) in each frame of a
  clip made by this module: keys `{side}_ankle`, `{side}_toe`, values (T,) bool."""
  generator = motion.source.get("generator")
  if motion.source.get("format") != "synthetic" or generator not in ("walk", "squat", "upper_body"):
    raise ValueError(f"{motion.name}: not a clip made by cwi.motion.synthetic")
  joints = [f"{side}_{part}" for side in SIDES for part in ("ankle", "toe")]
  if generator != "walk":
    return {joint: np.ones(motion.num_frames, dtype=bool) for joint in joints}
  gait = _GaitTiming.from_source(motion.source)
  t = np.arange(motion.num_frames) / motion.fps
  contacts = {}
  for side in SIDES:
    u = gait.phase(t, side)
    contacts[f"{side}_ankle"] = u < gait.flat
    contacts[f"{side}_toe"] = u < gait.flat + gait.roll
  return contacts


def synthetic_corpus(
  seed: int = 0,
  num_upper: int = 3,
  num_walk: int = 4,
  num_squat: int = 2,
  fps: float = DEFAULT_FPS,
) -> list[HumanMotion]:
  """A small varied set: walks (straight at different speeds, turning, slow with a curve, and
  alternately backward or sideways), squats of different depths and periods, gesture clips.
  Names are `synthetic_<generator>_<index>`; each clip's own seed is in its source."""
  _check_seed(seed)
  rng = np.random.default_rng(seed)
  clips: list[HumanMotion] = []

  def child_seed() -> int:
    return int(rng.integers(0, 2**31 - 1))

  def named(motion: HumanMotion, index: int) -> HumanMotion:
    name = f"synthetic_{motion.source['generator']}_{index:03d}"
    return replace(motion, source={**motion.source, "name": name})

  for i in range(num_walk):
    kind = i % 4
    duration = rng.uniform(6.0, 10.0)
    turn = rng.choice([-1.0, 1.0])
    if kind == 0:
      motion = walk(duration, rng.uniform(0.9, 1.6), 0.0, None, child_seed(), fps)
    elif kind == 1:
      motion = walk(
        duration, rng.uniform(0.7, 1.3), turn * rng.uniform(0.3, 0.6), None, child_seed(), fps
      )
    elif kind == 2:
      motion = walk(
        duration, rng.uniform(0.4, 0.8), turn * rng.uniform(0.0, 0.3), None, child_seed(), fps
      )
    elif (i // 4) % 2 == 0:
      motion = walk(duration, -rng.uniform(0.3, 0.6), 0.0, None, child_seed(), fps)
    else:
      lateral = turn * rng.uniform(0.15, 0.3)
      motion = walk(duration, 0.0, 0.0, None, child_seed(), fps, lateral_mps=lateral)
    clips.append(named(motion, i))
  for i in range(num_squat):
    period = rng.uniform(2.5, 4.0)
    depth = rng.uniform(0.2, 0.4)
    clips.append(named(squat(period * rng.integers(2, 4), depth, period, child_seed(), fps), i))
  for i in range(num_upper):
    clips.append(named(upper_body(rng.uniform(10.0, 15.0), child_seed(), fps), i))
  return clips
