"""Skeleton presets: map an exporter's joint names to canonical joints, and BVH -> `HumanMotion`.

A preset is a table of candidate source names per canonical joint plus a signature: names that
must all be present for the preset to apply. Detection compares name sets (case-insensitive, with
namespace prefixes such as `mixamorig:` stripped), never joint counts, so a file with extra finger
or twist joints is still recognised. Rest poses, axes and offsets differ between releases too;
none of that is assumed here: the up axis comes from the motion itself, the rest frame from the
rest pose, and the unit from the leg length (`detect_unit_scale`).

A skeleton that matches no preset needs a YAML mapping file:

    name: my_rig              # recorded in provenance
    joints:                   # canonical joint: joint name in the file ("<joint>_end" = End Site)
      pelvis: Hips
      left_hip: LeftUpLeg
      ...
    unit_scale: 0.01          # optional, metres per file unit (detected when absent)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from cwi.geometry import matrix_to_wxyz
from cwi.motion.bvh import BvhClip
from cwi.motion.human import (
  CANONICAL_JOINTS,
  CANONICAL_PARENTS,
  REQUIRED_JOINTS,
  SIDES,
  HumanMotion,
  MotionFormatError,
)


class UnknownSkeletonError(MotionFormatError):
  """No preset matches the file's joint names."""


@dataclass(frozen=True)
class SkeletonMapping:
  """Canonical joint -> candidate source joint names (first present one wins)."""

  name: str
  joints: dict[str, tuple[str, ...]]
  signature: tuple[str, ...] = ()
  unit_scale: float | None = None
  """Metres per file unit; None = detect from the skeleton."""

  def resolve(self, joint_names: tuple[str, ...]) -> dict[str, int]:
    """Canonical joint -> index in `joint_names`, for the joints this mapping finds."""
    lookup = {_normalise(n): i for i, n in enumerate(joint_names)}
    found = {}
    for canonical, candidates in self.joints.items():
      for candidate in candidates:
        if _normalise(candidate) in lookup:
          found[canonical] = lookup[_normalise(candidate)]
          break
    return found

  def matches(self, joint_names: tuple[str, ...]) -> bool:
    names = {_normalise(n) for n in joint_names}
    if not all(_normalise(s) in names for s in self.signature):
      return False
    return all(j in self.resolve(joint_names) for j in REQUIRED_JOINTS)


def _normalise(name: str) -> str:
  return name.rsplit(":", 1)[-1].rsplit("|", 1)[-1].lower()


def _sided(table: dict[str, tuple[str, ...]], left: str, right: str) -> dict[str, tuple[str, ...]]:
  """Expand '{s}' in a per-side table into left/right canonical names and exporter tokens."""
  out = {}
  for canonical, candidates in table.items():
    for side, token in zip(SIDES, (left, right), strict=True):
      out[f"{side}_{canonical}"] = tuple(c.format(s=token) for c in candidates)
  return out


_CENTRE_CMU = {
  "pelvis": ("Hips",),
  "spine": ("Spine", "LowerBack"),
  "chest": ("Spine1",),
  "neck": ("Neck1", "Neck"),
  "head": ("Head",),
}
_LIMBS_CMU = {
  "hip": ("{s}UpLeg",),
  "knee": ("{s}Leg",),
  "ankle": ("{s}Foot",),
  "toe": ("{s}ToeBase", "{s}Toe", "{s}Foot_end"),
  "collar": ("{s}Shoulder",),
  "shoulder": ("{s}Arm",),
  "elbow": ("{s}ForeArm",),
  "wrist": ("{s}Hand",),
  "hand": ("{s}HandMiddle1", "{s}HandIndex1", "{s}HandIndex1_end", "{s}Hand_end"),
}

_LIMBS_SMPL = {
  "hip": ("{s}hip",),
  "knee": ("{s}knee",),
  "ankle": ("{s}ankle",),
  "toe": ("{s}foot", "{s}toe", "{s}toes", "{s}ankle_end"),
  "collar": ("{s}collar", "{s}clavicle"),
  "shoulder": ("{s}shoulder",),
  "elbow": ("{s}elbow",),
  "wrist": ("{s}wrist",),
  "hand": ("{s}hand", "{s}wrist_end"),
}
"""SMPL's body joints per side. SMPL's `foot` is the ball of the foot (our toe); its `hand` (joint
22/23, absent from 22-joint exports) a point on the hand beyond the wrist."""

PRESETS: tuple[SkeletonMapping, ...] = (
  SkeletonMapping(
    name="cmu",
    joints={**_CENTRE_CMU, **_sided(_LIMBS_CMU, "Left", "Right")},
    signature=("LowerBack", "Spine1", "LeftUpLeg", "LeftForeArm"),
  ),
  SkeletonMapping(
    name="cmu_daz",
    joints={
      "pelvis": ("hip",),
      "spine": ("abdomen",),
      "chest": ("chest",),
      "neck": ("neck",),
      "head": ("head",),
      **_sided(
        {
          "hip": ("{s}Thigh",),
          "knee": ("{s}Shin",),
          "ankle": ("{s}Foot",),
          "toe": ("{s}Toe", "{s}Foot_end"),
          "collar": ("{s}Collar",),
          "shoulder": ("{s}Shldr",),
          "elbow": ("{s}ForeArm",),
          "wrist": ("{s}Hand",),
          "hand": ("{s}Mid1", "{s}Index1", "{s}Hand_end"),
        },
        "l",
        "r",
      ),
    },
    signature=("hip", "abdomen", "lThigh", "lShldr"),
  ),
  SkeletonMapping(
    name="cmu_3dsmax",
    joints={
      "pelvis": ("Hips",),
      "spine": ("lowerback", "Spine"),
      "chest": ("Chest", "Spine1"),
      "neck": ("Neck",),
      "head": ("Head",),
      **_sided(
        {
          "hip": ("{s}Hip",),
          "knee": ("{s}Knee",),
          "ankle": ("{s}Ankle",),
          "toe": ("{s}Toe", "{s}Ankle_end"),
          "collar": ("{s}Collar",),
          "shoulder": ("{s}Shoulder",),
          "elbow": ("{s}Elbow",),
          "wrist": ("{s}Wrist",),
          "hand": ("{s}Fingers", "{s}Finger", "{s}Wrist_end"),
        },
        "Left",
        "Right",
      ),
    },
    signature=("Hips", "LeftHip", "LeftKnee", "LeftElbow", "LeftWrist"),
  ),
  SkeletonMapping(
    name="lafan1",
    joints={
      **_CENTRE_CMU,
      "chest": ("Spine2", "Spine1"),
      "neck": ("Neck",),
      **_sided({**_LIMBS_CMU, "toe": ("{s}Toe", "{s}Toe_end")}, "Left", "Right"),
    },
    signature=("Spine2", "LeftToe", "LeftUpLeg"),
  ),
  SkeletonMapping(
    name="mixamo",
    joints={
      **_CENTRE_CMU,
      "chest": ("Spine2", "Spine1"),
      "neck": ("Neck",),
      **_sided(_LIMBS_CMU, "Left", "Right"),
    },
    signature=("Spine2", "LeftToeBase", "LeftUpLeg"),
  ),
  # AMASS-derived BVH files: SMPL's joints under short names (root, lhip, lknee, ..., rwrist).
  # SMPL's spine2 has no canonical slot; spine1 -> spine3 spans it.
  SkeletonMapping(
    name="smpl",
    joints={
      "pelvis": ("root", "pelvis"),
      "spine": ("spine1", "lowerback"),
      "chest": ("spine3", "chest", "upperback"),
      "neck": ("neck",),
      "head": ("head",),
      **_sided(_LIMBS_SMPL, "l", "r"),
    },
    signature=("root", "lhip", "lknee", "lankle", "rwrist"),
  ),
  # The same joints under SMPL's own names (Pelvis, L_Hip, ..., R_Wrist).
  SkeletonMapping(
    name="smpl_full",
    joints={
      "pelvis": ("Pelvis",),
      "spine": ("Spine1",),
      "chest": ("Spine3",),
      "neck": ("Neck",),
      "head": ("Head",),
      **_sided(_LIMBS_SMPL, "L_", "R_"),
    },
    signature=("Pelvis", "L_Hip", "L_Knee", "Spine3", "R_Wrist"),
  ),
)


def preset(name: str) -> SkeletonMapping:
  for p in PRESETS:
    if p.name == name:
      return p
  raise KeyError(f"unknown skeleton preset '{name}'; presets: {', '.join(p.name for p in PRESETS)}")


def detect_preset(joint_names: tuple[str, ...], where: str | Path) -> SkeletonMapping:
  """The preset whose signature and required joints all match (the most joints found wins)."""
  candidates = [p for p in PRESETS if p.matches(joint_names)]
  if not candidates:
    shown = ", ".join(n for n in joint_names if not n.endswith("_end"))
    raise UnknownSkeletonError(
      f"{where}: skeleton: the joint names match no preset ({', '.join(p.name for p in PRESETS)}). "
      f"Joints found: {shown}. Write a YAML mapping file (canonical joint: joint name in the "
      f"file, for {', '.join(REQUIRED_JOINTS)}; see cwi.motion.presets) and pass it with "
      f"--mapping FILE."
    )
  return max(candidates, key=lambda p: len(p.resolve(joint_names)))


def load_mapping(path: str | Path) -> SkeletonMapping:
  """Read a YAML mapping file (format in the module docstring)."""
  path = Path(path)
  try:
    data = yaml.safe_load(path.read_text())
  except (OSError, yaml.YAMLError) as err:
    raise MotionFormatError(f"{path}: cannot read the mapping file: {err}") from err
  if not isinstance(data, dict) or not isinstance(data.get("joints"), dict):
    raise MotionFormatError(f"{path}: joints: expected a mapping 'canonical joint: file joint'")
  unknown = [k for k in data["joints"] if k not in CANONICAL_PARENTS]
  if unknown:
    raise MotionFormatError(
      f"{path}: joints: unknown canonical joints {unknown}; known: {', '.join(CANONICAL_JOINTS)}"
    )
  missing = [k for k in REQUIRED_JOINTS if k not in data["joints"]]
  if missing:
    raise MotionFormatError(f"{path}: joints: required canonical joints missing: {missing}")
  scale = data.get("unit_scale")
  is_number = isinstance(scale, int | float) and not isinstance(scale, bool)
  if scale is not None and not (is_number and scale > 0):
    raise MotionFormatError(f"{path}: unit_scale: expected a positive number, got {scale!r}")
  return SkeletonMapping(
    name=str(data.get("name", path.stem)),
    joints={k: (str(v),) for k, v in data["joints"].items()},
    unit_scale=None if scale is None else float(scale),
  )


KNOWN_UNITS: dict[str, float] = {
  "m": 1.0,
  "cm": 0.01,
  "mm": 0.001,
  "inch": 0.0254,
  "foot": 0.3048,
  "cmu_asf": 0.0254 / 0.45,
}
"""Units exporters use, in metres. `cmu_asf`: the CMU ASF length unit (1/0.45 inch) that the
cgspeed BVH conversions keep."""

ADULT_LEG_LENGTH_M = 0.82
"""Thigh + shank (hip to ankle joint) of an adult about 1.70 m tall: the unit is inferred from it,
then snapped to a known unit within a factor 1.4."""


def detect_unit_scale(leg_length_units: float) -> tuple[float, str]:
  """Metres per file unit from the rest-pose leg length, and the unit's name."""
  if not leg_length_units > 0:
    raise ValueError(f"leg length must be positive, got {leg_length_units}")
  estimate = ADULT_LEG_LENGTH_M / leg_length_units
  name, unit = min(KNOWN_UNITS.items(), key=lambda kv: abs(np.log(kv[1] / estimate)))
  if abs(np.log(unit / estimate)) < np.log(1.4):
    return unit, name
  return estimate, "estimated from leg length"


def _frame_from(up: np.ndarray, left: np.ndarray) -> np.ndarray:
  """Rotation whose rows are canonical x (forward), y (left), z (up) in source axes."""
  z = up / np.linalg.norm(up)
  y = left - z * (left @ z)
  if np.linalg.norm(y) < 1e-9:
    raise ValueError("left and up directions are parallel")
  y = y / np.linalg.norm(y)
  return np.stack([np.cross(y, z), y, z])


def _snap_to_axis(v: np.ndarray) -> tuple[np.ndarray, str]:
  axis = int(np.argmax(np.abs(v)))
  sign = np.sign(v[axis])
  out = np.zeros(3)
  out[axis] = sign
  return out, f"{'+' if sign > 0 else '-'}{'XYZ'[axis]}"


def human_motion_from_bvh(clip: BvhClip, mapping: SkeletonMapping | None = None) -> HumanMotion:
  """Canonical `HumanMotion` from a parsed BVH clip (preset detected unless `mapping` is given)."""
  where = clip.path
  if clip.num_frames < 2:
    raise MotionFormatError(f"{where}: Frames: {clip.num_frames}, expected at least 2")
  mapping = mapping or detect_preset(clip.joint_names, where)
  found = mapping.resolve(clip.joint_names)
  missing = [j for j in REQUIRED_JOINTS if j not in found]
  if missing:
    raise MotionFormatError(
      f"{where}: skeleton: mapping '{mapping.name}' finds no joint for {missing}; "
      f"joints in the file: {', '.join(clip.joint_names)}"
    )
  pos_file, rot_file = clip.forward_kinematics_matrices()
  rest_clip = BvhClip(
    path=clip.path,
    joint_names=clip.joint_names,
    parents=clip.parents,
    offsets=clip.offsets,
    rotation_orders=clip.rotation_orders,
    rotations_deg=np.zeros((1, *clip.rotations_deg.shape[1:])),
    translations=clip.offsets[None],
    frame_time=clip.frame_time,
  )
  rest_file = rest_clip.forward_kinematics()[0][0]

  def pick(array: np.ndarray, canonical: str) -> np.ndarray:
    return array[..., found[canonical], :]

  legs = [
    np.linalg.norm(pick(rest_file, f"{s}_knee") - pick(rest_file, f"{s}_hip"))
    + np.linalg.norm(pick(rest_file, f"{s}_ankle") - pick(rest_file, f"{s}_knee"))
    for s in SIDES
  ]
  if mapping.unit_scale is not None:
    scale, unit = mapping.unit_scale, "from mapping file"
  else:
    try:
      scale, unit = detect_unit_scale(float(np.mean(legs)))
    except ValueError:
      raise MotionFormatError(
        f"{where}: skeleton: legs have zero length in the rest pose"
      ) from None

  # World up from the motion (head above the feet), rest frame from the rest pose: they differ for
  # exporters whose zero pose lies down and whose root rotation stands the body up.
  def up_and_left(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    feet = 0.5 * (pick(points, "left_ankle") + pick(points, "right_ankle"))
    return pick(points, "head") - feet, pick(points, "left_hip") - pick(points, "right_hip")

  up_world, up_name = _snap_to_axis(np.median(up_and_left(pos_file)[0], axis=0))
  world = _frame_from(up_world, up_and_left(pos_file[:1])[1][0])
  rest_up, rest_left = up_and_left(rest_file)
  rest_frame = _frame_from(_snap_to_axis(rest_up)[0], rest_left)

  # Canonical joints in canonical order; optional joints that coincide with their parent
  # (zero-length bones, e.g. CMU's LeftShoulder at Spine1) carry no direction and are dropped.
  names: list[str] = []
  for canonical in CANONICAL_JOINTS:
    if canonical not in found:
      continue
    parent = CANONICAL_PARENTS[canonical]
    while parent is not None and parent not in names:
      parent = CANONICAL_PARENTS[parent]
    if (
      canonical not in REQUIRED_JOINTS
      and parent is not None
      and np.linalg.norm(pick(rest_file, canonical) - pick(rest_file, parent)) * scale < 1e-3
    ):
      continue
    names.append(canonical)
  index = [found[n] for n in names]
  positions = np.einsum("ab,tjb->tja", world, pos_file[:, index]) * scale
  rest = (rest_file[index] @ rest_frame.T) * scale
  global_rot = rot_file[:, index]
  rotations = matrix_to_wxyz(world @ global_rot @ rest_frame.T)
  return HumanMotion(
    fps=clip.fps,
    joint_names=tuple(names),
    positions=positions,
    rotations=rotations,
    rest_positions=rest,
    source={
      "path": str(clip.path),
      "name": clip.path.stem,
      "format": "bvh",
      "skeleton": mapping.name,
      "unit_scale_m": float(scale),
      "unit": unit,
      "up_axis": up_name,
      "source_fps": float(clip.fps),
    },
  ).validate()
