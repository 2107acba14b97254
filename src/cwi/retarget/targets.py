"""Human -> robot targets: scale the human to the robot and put the robot's soles on the ground.

Scaling is per segment, fitted from the two rest poses. Limb bones (thigh, shank, upper arm,
forearm, hand) keep the human's direction at every frame and take the robot's length. The rigid
parts (pelvis: hip centre -> hips and base; torso: shoulder centre -> shoulders, head) take the
robot's own offsets, turned by the human's pelvis rotation (calibrated to be upright where the
human stands upright: `calibrate_pelvis`) and torso frame. The hip centre moves like the human's,
scaled by the leg-length ratio (so strides and squat depths fit the robot's legs); the shoulder
centre hangs from it along the human's trunk, scaled by the trunk-length ratio.

Ground alignment: a smooth vertical shift, interpolated through the stance frames, puts the target
ankles in flat-foot stance at the robot's ankle height above its sole (captures drift in height by
centimetres). Stance ("contact") frames are where a foot is nearly still and near the lowest
height the feet reach within about a second. Stance ankles are put at the robot's stance height by
a per-foot correction interpolated between stance frames, so the ankle targets have no step where
a stance label switches.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter1d, uniform_filter1d
from scipy.spatial.transform import Rotation

from cwi.motion.human import SIDES, HumanMotion
from cwi.retarget.robot_points import KEY_POINT_ROLES, RobotPoints, hand_rest_frame

CONTACT_HEIGHT_M = 0.04
"""A foot within this height of its lowest plateau (and slower than `CONTACT_SPEED_MPS`) is in
stance."""
CONTACT_SPEED_MPS = 0.35
MAX_JOINT_SPEED_MPS = 25.0
"""Faster joint motion than this is a capture glitch (e.g. the T-pose frame 0 of CMU files)."""
UPRIGHT_TRUNK_MAX_RAD = np.radians(10.0)
"""Upright stance: the trunk (hip centre -> shoulder centre) within this of vertical ..."""
UPRIGHT_LEG_MIN_STRETCH = 0.95
"""... and each hip -> ankle distance at least this share of the thigh + shank length."""
UPRIGHT_MIN_SECONDS = 0.2
"""The pelvis is calibrated only on at least this much upright stance."""


@dataclass(frozen=True)
class Targets:
  """What the solver matches, per frame (T) at the output rate."""

  points: np.ndarray
  """(T, K, 3) target positions of the robot points in `KEY_POINT_ROLES` order."""
  hand_frames: np.ndarray
  """(T, 2, 3, 3) target canonical hand frames (left, right)."""
  toe_directions: np.ndarray
  """(T, 2, 2) unit horizontal foot directions (ankle -> toe); zero where unknown."""
  contact: np.ndarray
  """(T, 2) bool, flat-foot stance of the left and right foot."""
  pelvis_frames: np.ndarray
  """(T, 3, 3) human pelvis orientation relative to the rest pose, calibrated to be upright in
  upright stance (`calibrate_pelvis`): the base orientation aimed for (initial guess of the
  solver)."""
  pelvis_tilt_correction_rad: float
  """The constant tilt `calibrate_pelvis` removed from the pelvis rotation (0 without upright
  stance)."""
  scales: dict[str, float]
  ground_shift_m: np.ndarray
  """(T,) vertical shift applied to the scaled targets."""


def longest_continuous_span(motion: HumanMotion, max_speed: float = MAX_JOINT_SPEED_MPS):
  """(start, stop) of the longest run of frames without a jump faster than `max_speed`."""
  jumps = np.linalg.norm(np.diff(motion.positions, axis=0), axis=-1).max(axis=1) * motion.fps
  breaks = np.flatnonzero(jumps > max_speed)
  edges = np.concatenate([[0], breaks + 1, [motion.num_frames]])
  longest = int(np.argmax(np.diff(edges)))
  return int(edges[longest]), int(edges[longest + 1])


def _unit(v: np.ndarray) -> np.ndarray:
  return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def body_frame(left: np.ndarray, up: np.ndarray) -> np.ndarray:
  """(..., 3, 3) frames, columns forward, left, up: left exactly along `left`, up made
  perpendicular to it (the shoulder line is rigid on the torso; the trunk direction is not)."""
  y = _unit(left)
  z = _unit(up - y * np.sum(up * y, axis=-1, keepdims=True))
  return np.stack([np.cross(y, z), y, z], axis=-1)


def _trunk_top(m: HumanMotion, points: np.ndarray) -> np.ndarray:
  return 0.5 * (
    points[..., m.index("left_shoulder"), :] + points[..., m.index("right_shoulder"), :]
  )


def _hip_centre(m: HumanMotion, points: np.ndarray) -> np.ndarray:
  return 0.5 * (points[..., m.index("left_hip"), :] + points[..., m.index("right_hip"), :])


def upright_stance(human: HumanMotion) -> np.ndarray:
  """(T,) bool: the trunk near vertical and both legs nearly straight."""
  p, rest = human.positions, human.rest_positions
  trunk = _trunk_top(human, p) - _hip_centre(human, p)
  upright = _unit(trunk)[:, 2] > np.cos(UPRIGHT_TRUNK_MAX_RAD)
  for s in SIDES:
    hip, knee, ankle = (human.index(f"{s}_{j}") for j in ("hip", "knee", "ankle"))
    leg = np.linalg.norm(rest[knee] - rest[hip]) + np.linalg.norm(rest[ankle] - rest[knee])
    stretch = np.linalg.norm(p[:, ankle] - p[:, hip], axis=-1)
    upright &= (stretch >= UPRIGHT_LEG_MIN_STRETCH * leg) & (p[:, ankle, 2] < p[:, hip, 2])
  return upright


def calibrate_pelvis(human: HumanMotion, pelvis_frame: np.ndarray) -> tuple[np.ndarray, float]:
  """Remove the constant tilt of the source's pelvis joint: (T, 3, 3) frames upright in upright
  stance, and the tilt removed in radians.

  A skeleton's pelvis rotation is the pelvis bone's, not the body's: a body-model fit carries the
  subject's pelvic tilt, the hips and spine bending the other way (issue 15 reports a standing
  AMASS clip whose base came out about 10 degrees back; the 16 CMU clips carry 0.6-24.6
  degrees), and copied to the robot it tilted the base, the frame every upper-body feature is
  expressed in.
  The tilt is measured where the body's geometry is upright (`upright_stance`) as the mean of
  world up seen from the pelvis, and turned away by the smallest rotation; with too little
  upright stance nothing is changed."""
  upright = upright_stance(human)
  if upright.sum() < max(2, round(UPRIGHT_MIN_SECONDS * human.fps)):
    return pelvis_frame, 0.0
  up_in_pelvis = _unit(pelvis_frame[upright, 2, :].mean(axis=0))
  axis = np.cross([0.0, 0.0, 1.0], up_in_pelvis)
  angle = float(np.arctan2(np.linalg.norm(axis), up_in_pelvis[2]))
  correction = Rotation.from_rotvec(_unit(axis) * angle).as_matrix()
  return pelvis_frame @ correction, angle


def build_targets(human: HumanMotion, robot: RobotPoints) -> Targets:
  """Scaled, ground-aligned targets for `robot` from a human clip (already at the output rate)."""
  h, r = human, robot.rest_points
  p = h.positions
  rest = h.rest_positions

  def seg(points: np.ndarray, a: str, b: str) -> np.ndarray:
    return points[..., h.index(b), :] - points[..., h.index(a), :]

  def length(a: str, b: str) -> float:
    return float(np.linalg.norm(seg(rest, a, b)))

  def robot_length(a: str, b: str) -> float:
    return float(np.linalg.norm(r[b] - r[a]))

  robot_hips = 0.5 * (r["left_hip"] + r["right_hip"])
  robot_top = 0.5 * (r["left_shoulder"] + r["right_shoulder"])
  leg_h = np.mean(
    [length(f"{s}_hip", f"{s}_knee") + length(f"{s}_knee", f"{s}_ankle") for s in SIDES]
  )
  leg_r = np.mean(
    [robot_length(f"{s}_hip", f"{s}_knee") + robot_length(f"{s}_knee", f"{s}_ankle") for s in SIDES]
  )
  scales = {"leg": float(leg_r / leg_h)}
  trunk_h = float(np.linalg.norm(_trunk_top(h, rest) - _hip_centre(h, rest)))
  scales["trunk"] = float(np.linalg.norm(robot_top - robot_hips) / trunk_h)

  hip_centre = _hip_centre(h, p) * scales["leg"]
  # The rest pose faces +X with Z up (HumanMotion's contract), like the robot's base at its zero
  # pose, so the pelvis rotation relative to rest is the base orientation to aim for.
  pelvis_frame, pelvis_tilt = calibrate_pelvis(
    h, Rotation.from_quat(h.rotations[:, h.index("pelvis")][:, [1, 2, 3, 0]]).as_matrix()
  )
  # The torso frame comes from geometry (shoulder line, trunk direction), relative to the same
  # geometric frame of the robot at its zero pose.
  trunk = _trunk_top(h, p) - _hip_centre(h, p)
  torso_frame = body_frame(seg(p, "right_shoulder", "left_shoulder"), trunk)
  robot_torso = body_frame(r["left_shoulder"] - r["right_shoulder"], robot_top - robot_hips)
  top = hip_centre + scales["trunk"] * trunk

  def on_torso(role: str) -> np.ndarray:
    return top + torso_frame @ (robot_torso.T @ (r[role] - robot_top))

  out: dict[str, np.ndarray] = {"pelvis": hip_centre + pelvis_frame @ (r["pelvis"] - robot_hips)}

  def limb(chain: tuple[str, ...], start: np.ndarray) -> None:
    out[chain[0]] = start
    for a, b in itertools.pairwise(chain):
      if not h.has(b):
        continue
      ratio = robot_length(a, b) / max(length(a, b), 1e-6)
      scales[b.split("_", 1)[1]] = ratio
      out[b] = out[a] + ratio * seg(p, a, b)

  for s in SIDES:
    limb(
      (f"{s}_hip", f"{s}_knee", f"{s}_ankle"),
      hip_centre + pelvis_frame @ (r[f"{s}_hip"] - robot_hips),
    )
    limb(
      (f"{s}_shoulder", f"{s}_elbow", f"{s}_wrist", f"{s}_hand"),
      on_torso(f"{s}_shoulder"),
    )
    if f"{s}_hand" not in out:
      # No hand joint in the source: continue the forearm by the robot's hand length.
      forearm = _unit(seg(p, f"{s}_elbow", f"{s}_wrist"))
      out[f"{s}_hand"] = out[f"{s}_wrist"] + robot_length(f"{s}_wrist", f"{s}_hand") * forearm
  # The head point rides on the torso (robots without a neck name their torso as `head_body`).
  out["head"] = on_torso("head")
  points = np.stack([out[role] for role in KEY_POINT_ROLES], axis=1)

  # Stance: a slow foot near the lowest height it reaches within about a second (captures drift
  # by centimetres in height over a walk, so a clip-wide threshold misses whole steps).
  ankles = points[:, [KEY_POINT_ROLES.index(f"{s}_ankle") for s in SIDES]]
  speed = np.zeros(ankles.shape[:2])
  speed[1:] = np.linalg.norm(np.diff(ankles, axis=0), axis=-1) * h.fps
  speed[0] = speed[1]
  window = max(1, round(h.fps))
  local_low = minimum_filter1d(ankles[..., 2].min(axis=1), size=2 * window + 1, mode="nearest")
  contact = (ankles[..., 2] < local_low[:, None] + CONTACT_HEIGHT_M) & (speed < CONTACT_SPEED_MPS)
  # Ground alignment: a smooth vertical shift through the stance ankles to the robot's ankle
  # height above its sole.
  stance_height = np.mean([robot.rest_sole_height(i) for i in range(2)])
  frames = np.flatnonzero(contact.any(axis=1))
  if len(frames):
    stance_z = np.array([ankles[f, contact[f], 2].mean() for f in frames])
    ground = np.interp(np.arange(h.num_frames), frames, stance_z)
    ground = uniform_filter1d(ground, size=window, mode="nearest")
  else:
    ground = np.full(h.num_frames, np.percentile(ankles[..., 2], 2))
  shift = stance_height - ground
  points = points + shift[:, None, None] * np.array([0.0, 0.0, 1.0])
  # A stance ankle is put at the stance height (else the sole-on-ground term fights it), by a
  # per-foot vertical correction known at the stance frames and interpolated between them, so the
  # swing targets join the stance ones without a step (setting stance frames alone dropped an
  # ankle by up to 3 cm in one frame where the capture's two feet stand at different heights).
  # An ankle below its stance height can only be reached by pushing the sole into the ground: it
  # is raised to it.
  ankle_cols = [KEY_POINT_ROLES.index(f"{s}_ankle") for s in SIDES]
  ankle_z = points[:, ankle_cols, 2]
  correction = np.zeros_like(ankle_z)
  for side in range(2):
    on = np.flatnonzero(contact[:, side])
    if len(on):
      correction[:, side] = np.interp(
        np.arange(h.num_frames), on, stance_height - ankle_z[on, side]
      )
  points[:, ankle_cols, 2] = np.maximum(ankle_z + correction, stance_height)

  hand_frames = np.empty((h.num_frames, 2, 3, 3))
  for i, s in enumerate(SIDES):
    end = f"{s}_hand" if h.has(f"{s}_hand") else f"{s}_wrist"
    start = f"{s}_wrist" if end.endswith("hand") else f"{s}_elbow"
    rest_frame = hand_rest_frame(seg(rest, start, end), s)
    wrist_rot = Rotation.from_quat(h.rotations[:, h.index(f"{s}_wrist")][:, [1, 2, 3, 0]])
    hand_frames[:, i] = wrist_rot.as_matrix() @ rest_frame

  toe_directions = np.zeros((h.num_frames, 2, 2))
  for i, s in enumerate(SIDES):
    if h.has(f"{s}_toe"):
      d = seg(p, f"{s}_ankle", f"{s}_toe")[:, :2]
      norm = np.linalg.norm(d, axis=-1, keepdims=True)
      toe_directions[:, i] = np.where(norm > 0.02, d / np.maximum(norm, 1e-9), 0.0)
  return Targets(
    points=points,
    hand_frames=hand_frames,
    toe_directions=toe_directions,
    contact=contact,
    pelvis_frames=pelvis_frame,
    pelvis_tilt_correction_rad=pelvis_tilt,
    scales=scales,
    ground_shift_m=shift,
  )
