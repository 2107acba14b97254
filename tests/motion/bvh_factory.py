"""BVH files for tests: a small writer, and a human-like skeleton under each preset's naming.

The human skeleton is defined in canonical terms (metres, Z up, facing +X, left +Y; joint names of
`cwi.motion.human`) with a smooth motion: the root walks slowly forward and every canonical joint
turns on sinusoids. `human_bvh` then writes it as an exporter would: the preset's joint names plus
extra non-canonical joints (fingers, a zero-offset `LHipJoint`, a `LowerBack` between pelvis and
spine, ...), a chosen unit and a chosen axis convention. If `M` maps canonical axes to file axes
(file vector = M @ canonical vector) and `u` is metres per file unit:

  file offsets = M o / u,  file root positions = M p / u,  file local rotations = M R M^T

(the latter converted to each joint's Euler order). The ground truth (canonical positions per
frame, computed here with a forward kinematics of our own) comes with the file, so an importer can
be checked against it.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from cwi.motion.human import CANONICAL_JOINTS, CANONICAL_PARENTS, SIDES

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")

UNITS: dict[str, float] = {
  "m": 1.0,
  "cm": 0.01,
  "inch": 0.0254,
  "cmu_asf": 0.0254 / 0.45,
  "dm": 0.1,
}
"""Metres per file unit. `dm` is a unit no exporter uses (the importer has to estimate it)."""

AXES: dict[str, np.ndarray] = {
  # Columns: where canonical forward (+X), left (+Y) and up (+Z) point in the file's axes.
  "z_up": np.eye(3),
  "y_up": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
  "z_up_facing_minus_y": np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
}
"""Axis maps M (file = M @ canonical), all right-handed: `z_up` = canonical (Z up, facing +X);
`y_up` = most exporters (Y up, facing +Z, left +X); `z_up_facing_minus_y` = Blender-like."""

UP_AXIS: dict[str, str] = {"z_up": "+Z", "y_up": "+Y", "z_up_facing_minus_y": "+Z"}
"""The file's up axis for each axis map, as the importer names it."""

PRESET_NAMINGS = ("cmu", "cmu_daz", "cmu_3dsmax", "lafan1", "mixamo", "smpl")
"""Namings of the presets in `cwi.motion.presets`; `custom` is a made-up naming no preset knows."""

LEG_LENGTH_M = 0.84
"""Hip to ankle in the rest pose of the test skeleton."""

for _m in AXES.values():
  assert np.allclose(_m @ _m.T, np.eye(3)) and np.isclose(np.linalg.det(_m), 1.0)


# --- BVH writer ---------------------------------------------------------------------------------


def rotation_channels(order: str) -> tuple[str, ...]:
  """'ZYX' -> ('Zrotation', 'Yrotation', 'Xrotation')."""
  return tuple(f"{axis}rotation" for axis in order)


@dataclass(frozen=True)
class BvhSkeleton:
  """A BVH hierarchy. Joints may be listed in any order with parents first; the writer emits them
  depth first (and the MOTION columns in that order)."""

  names: tuple[str, ...]
  parents: tuple[int, ...]
  """Parent index per joint, -1 for the (single) root."""
  offsets: np.ndarray
  """(J, 3) OFFSET of each joint from its parent, file units."""
  channels: tuple[tuple[str, ...], ...]
  """CHANNELS per joint, in file order (position and rotation channel names)."""
  end_sites: dict[int, np.ndarray] = field(default_factory=dict)
  """Joint index -> OFFSET of its End Site, file units."""

  def index(self, name: str) -> int:
    return self.names.index(name)

  def rotation_order(self, joint: int) -> str:
    return "".join(ch[0] for ch in self.channels[joint] if ch.endswith("rotation"))


def _fmt(value: float) -> str:
  text = f"{value:.10g}"
  return "0" if text == "-0" else text


def _depth_first(parents: tuple[int, ...]) -> list[tuple[int, int]]:
  """(joint, depth) in depth-first order from the root."""
  roots = [j for j, p in enumerate(parents) if p < 0]
  if len(roots) != 1:
    raise ValueError(f"expected one root, got {roots}")
  children: dict[int, list[int]] = {j: [] for j in range(len(parents))}
  for j, p in enumerate(parents):
    if p >= 0:
      children[p].append(j)
  order: list[tuple[int, int]] = []
  stack = [(roots[0], 0)]
  while stack:
    joint, depth = stack.pop()
    order.append((joint, depth))
    stack.extend((c, depth + 1) for c in reversed(children[joint]))
  return order


def bvh_text(
  skeleton: BvhSkeleton,
  root_positions: np.ndarray,
  euler_deg: np.ndarray,
  frame_time: float,
  crlf: bool = False,
) -> str:
  """BVH text. `root_positions` (T, 3) file units feed the root's position channels; other joints'
  position channels repeat their OFFSET. `euler_deg` (T, J, 3): angle k of joint j goes to its k-th
  rotation channel (a joint with fewer rotation channels uses the first ones)."""
  order = _depth_first(skeleton.parents)
  children = {j: [c for c, p in enumerate(skeleton.parents) if p == j] for j, _ in order}
  lines = ["HIERARCHY"]
  closing: list[tuple[int, int]] = []  # (joint, depth) whose '}' is still to be written

  def close_until(depth: int) -> None:
    while closing and closing[-1][1] >= depth:
      joint, d = closing.pop()
      pad = "  " * d
      if joint in skeleton.end_sites:
        end = skeleton.end_sites[joint]
        lines.extend(
          [
            f"{pad}  End Site",
            f"{pad}  {{",
            f"{pad}    OFFSET {' '.join(_fmt(v) for v in end)}",
            f"{pad}  }}",
          ]
        )
      lines.append(f"{pad}}}")

  for joint, depth in order:
    close_until(depth)
    pad = "  " * depth
    keyword = "ROOT" if depth == 0 else "JOINT"
    channels = skeleton.channels[joint]
    lines.extend(
      [
        f"{pad}{keyword} {skeleton.names[joint]}",
        f"{pad}{{",
        f"{pad}  OFFSET {' '.join(_fmt(v) for v in skeleton.offsets[joint])}",
        f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}".rstrip(),
      ]
    )
    if joint in skeleton.end_sites and children[joint]:
      raise ValueError(f"joint {skeleton.names[joint]}: an End Site must be on a leaf joint")
    closing.append((joint, depth))
  close_until(0)

  num_frames = root_positions.shape[0]
  lines.extend(["MOTION", f"Frames: {num_frames}", f"Frame Time: {_fmt(frame_time)}"])
  for t in range(num_frames):
    values: list[float] = []
    for joint, depth in order:
      rot = 0
      for ch in skeleton.channels[joint]:
        if ch in POSITION_CHANNELS:
          axis = POSITION_CHANNELS.index(ch)
          source = root_positions[t] if depth == 0 else skeleton.offsets[joint]
          values.append(float(source[axis]))
        else:
          values.append(float(euler_deg[t, joint, rot]))
          rot += 1
    lines.append(" ".join(_fmt(v) for v in values))
  newline = "\r\n" if crlf else "\n"
  return newline.join(lines) + newline


def write_bvh(
  path: str | Path,
  skeleton: BvhSkeleton,
  root_positions: np.ndarray,
  euler_deg: np.ndarray,
  frame_time: float,
  crlf: bool = False,
) -> Path:
  path = Path(path)
  path.write_bytes(bvh_text(skeleton, root_positions, euler_deg, frame_time, crlf).encode())
  return path


# --- human-like test skeleton -------------------------------------------------------------------


def canonical_rest(rest: str = "T") -> dict[str, np.ndarray]:
  """Rest positions of the canonical joints (metres, Z up, facing +X, left +Y), about 1.70 m tall
  (head joint at 1.54 m, top of the head 1.70 m). `rest`: 'T' (arms horizontal) or 'A' (arms 45
  degrees down from the shoulder)."""
  if rest not in ("T", "A"):
    raise ValueError(f"rest must be 'T' or 'A', got {rest!r}")
  pos = {"pelvis": np.array([0.0, 0.0, 0.97])}
  pos["spine"] = pos["pelvis"] + [0.0, 0.0, 0.11]
  pos["chest"] = pos["spine"] + [0.0, 0.0, 0.17]
  pos["neck"] = pos["chest"] + [0.0, 0.0, 0.20]
  pos["head"] = pos["neck"] + [0.0, 0.0, 0.09]
  down = np.radians(45.0) if rest == "A" else 0.0
  for side, sign in zip(SIDES, (1.0, -1.0), strict=True):
    pos[f"{side}_hip"] = pos["pelvis"] + [0.0, 0.09 * sign, -0.06]
    pos[f"{side}_knee"] = pos[f"{side}_hip"] + [0.0, 0.0, -0.43]
    pos[f"{side}_ankle"] = pos[f"{side}_knee"] + [0.0, 0.0, -0.41]
    pos[f"{side}_toe"] = pos[f"{side}_ankle"] + [0.13, 0.0, -0.05]
    pos[f"{side}_collar"] = pos["chest"] + [0.0, 0.03 * sign, 0.16]
    pos[f"{side}_shoulder"] = pos[f"{side}_collar"] + [0.0, 0.15 * sign, 0.0]
    arm = np.array([0.0, np.cos(down) * sign, -np.sin(down)])
    pos[f"{side}_elbow"] = pos[f"{side}_shoulder"] + 0.28 * arm
    pos[f"{side}_wrist"] = pos[f"{side}_elbow"] + 0.25 * arm
    pos[f"{side}_hand"] = pos[f"{side}_wrist"] + 0.09 * arm
  return {name: pos[name] for name in CANONICAL_JOINTS}


@dataclass(frozen=True)
class _Node:
  name: str
  parent: str | None
  point: np.ndarray
  """Rest position, canonical metres."""
  canonical: str | None
  end: np.ndarray | None
  """End Site rest position, canonical metres (None: no End Site)."""
  end_canonical: str | None


class _Tree:
  """Builds an exporter's hierarchy on the canonical rest positions."""

  def __init__(self, rest: dict[str, np.ndarray]) -> None:
    self.rest = rest
    self.nodes: list[_Node] = []

  def add(
    self,
    name: str,
    parent: str | None,
    canonical: str | None = None,
    point: np.ndarray | None = None,
    end: np.ndarray | str | None = None,
  ) -> None:
    """A joint at canonical joint `canonical` (or at `point`); `end`: an End Site at a point, or
    at a canonical joint (that joint is then the End Site)."""
    if point is None:
      if canonical is None:
        raise ValueError(f"{name}: needs a canonical joint or a point")
      point = self.rest[canonical]
    end_canonical = end if isinstance(end, str) else None
    end_point = self.rest[end] if isinstance(end, str) else end
    self.nodes.append(_Node(name, parent, np.asarray(point), canonical, end_point, end_canonical))

  def lerp(self, a: str, b: str, f: float) -> np.ndarray:
    return self.rest[a] + f * (self.rest[b] - self.rest[a])

  def beyond(self, a: str, b: str, f: float) -> np.ndarray:
    """Past b on the line a -> b, by f times |ab|."""
    return self.rest[b] + f * (self.rest[b] - self.rest[a])

  def at(self, joint: str, vec: tuple[float, float, float], sign: float) -> np.ndarray:
    """rest[joint] + vec with y mirrored by `sign` (+1 left, -1 right)."""
    return self.rest[joint] + np.array([vec[0], vec[1] * sign, vec[2]])


def _sides(left: str, right: str) -> list[tuple[str, str, float]]:
  return [("left", left, 1.0), ("right", right, -1.0)]


def _head_top(t: _Tree) -> np.ndarray:
  return t.rest["head"] + [0.0, 0.0, 0.16]


def _cmu(t: _Tree) -> None:
  t.add("Hips", None, "pelvis")
  for side, tok, _ in _sides("Left", "Right"):
    t.add(f"{tok[0]}HipJoint", "Hips", point=t.rest["pelvis"])  # zero offset, as in CMU files
    t.add(f"{tok}UpLeg", f"{tok[0]}HipJoint", f"{side}_hip")
    t.add(f"{tok}Leg", f"{tok}UpLeg", f"{side}_knee")
    t.add(f"{tok}Foot", f"{tok}Leg", f"{side}_ankle")
    t.add(
      f"{tok}ToeBase",
      f"{tok}Foot",
      f"{side}_toe",
      end=t.beyond(f"{side}_ankle", f"{side}_toe", 0.3),
    )
  t.add("LowerBack", "Hips", point=t.lerp("pelvis", "spine", 0.5))
  t.add("Spine", "LowerBack", "spine")
  t.add("Spine1", "Spine", "chest")
  t.add("Neck", "Spine1", point=t.lerp("chest", "neck", 0.5))
  t.add("Neck1", "Neck", "neck")
  t.add("Head", "Neck1", "head", end=_head_top(t))
  for side, tok, sign in _sides("Left", "Right"):
    t.add(f"{tok}Shoulder", "Spine1", f"{side}_collar")
    t.add(f"{tok}Arm", f"{tok}Shoulder", f"{side}_shoulder")
    t.add(f"{tok}ForeArm", f"{tok}Arm", f"{side}_elbow")
    t.add(f"{tok}Hand", f"{tok}ForeArm", f"{side}_wrist")
    t.add(f"{tok}FingerBase", f"{tok}Hand", point=t.lerp(f"{side}_wrist", f"{side}_hand", 0.5))
    t.add(
      f"{tok}HandIndex1",
      f"{tok}FingerBase",
      f"{side}_hand",
      end=t.beyond(f"{side}_wrist", f"{side}_hand", 0.5),
    )
    thumb = t.at(f"{side}_wrist", (0.03, 0.03, 0.0), sign)
    t.add(f"{tok[0]}Thumb", f"{tok}Hand", point=thumb, end=thumb + np.array([0.03, 0.0, 0.0]))


def _cmu_daz(t: _Tree) -> None:
  t.add("hip", None, "pelvis")
  t.add("abdomen", "hip", "spine")
  t.add("chest", "abdomen", "chest")
  t.add("neck", "chest", "neck")
  t.add("head", "neck", "head")  # no End Site: the eyes hang from the head
  for side, tok, sign in _sides("l", "r"):
    eye = t.at("head", (0.08, 0.03, 0.06), sign)
    t.add(f"{side}Eye", "head", point=eye, end=eye + np.array([0.02, 0.0, 0.0]))
    t.add(f"{tok}Buttock", "hip", point=t.lerp("pelvis", f"{side}_hip", 0.5))
    t.add(f"{tok}Thigh", f"{tok}Buttock", f"{side}_hip")
    t.add(f"{tok}Shin", f"{tok}Thigh", f"{side}_knee")
    t.add(f"{tok}Foot", f"{tok}Shin", f"{side}_ankle", end=f"{side}_toe")
    t.add(f"{tok}Collar", "chest", f"{side}_collar")
    t.add(f"{tok}Shldr", f"{tok}Collar", f"{side}_shoulder")
    t.add(f"{tok}ForeArm", f"{tok}Shldr", f"{side}_elbow")
    t.add(f"{tok}Hand", f"{tok}ForeArm", f"{side}_wrist")
    t.add(
      f"{tok}Mid1", f"{tok}Hand", f"{side}_hand", end=t.beyond(f"{side}_wrist", f"{side}_hand", 0.4)
    )
    index = t.at(f"{side}_hand", (0.02, 0.0, 0.0), sign)
    t.add(
      f"{tok}Index1",
      f"{tok}Hand",
      point=index,
      end=index + (t.rest[f"{side}_hand"] - t.rest[f"{side}_wrist"]) * 0.4,
    )
    thumb = t.at(f"{side}_wrist", (0.03, 0.03, 0.0), sign)
    t.add(f"{tok}Thumb1", f"{tok}Hand", point=thumb, end=thumb + np.array([0.03, 0.0, 0.0]))


def _cmu_3dsmax(t: _Tree) -> None:
  t.add("Hips", None, "pelvis")
  for side, tok, _ in _sides("Left", "Right"):
    t.add(f"{tok}Hip", "Hips", f"{side}_hip")
    t.add(f"{tok}Knee", f"{tok}Hip", f"{side}_knee")
    t.add(f"{tok}Ankle", f"{tok}Knee", f"{side}_ankle")
    t.add(
      f"{tok}Toe", f"{tok}Ankle", f"{side}_toe", end=t.beyond(f"{side}_ankle", f"{side}_toe", 0.3)
    )
  t.add("Spine", "Hips", "spine")
  t.add("Chest", "Spine", "chest")
  t.add("Chest2", "Chest", point=t.lerp("chest", "neck", 0.4))
  t.add("Neck", "Chest2", "neck")
  t.add("Head", "Neck", "head", end=_head_top(t))
  for side, tok, _ in _sides("Left", "Right"):
    t.add(f"{tok}Collar", "Chest2", f"{side}_collar")
    t.add(f"{tok}Shoulder", f"{tok}Collar", f"{side}_shoulder")
    t.add(f"{tok}Elbow", f"{tok}Shoulder", f"{side}_elbow")
    t.add(f"{tok}Wrist", f"{tok}Elbow", f"{side}_wrist", end=f"{side}_hand")


def _lafan1(t: _Tree) -> None:
  t.add("Hips", None, "pelvis")
  for side, tok, _ in _sides("Left", "Right"):
    t.add(f"{tok}UpLeg", "Hips", f"{side}_hip")
    t.add(f"{tok}Leg", f"{tok}UpLeg", f"{side}_knee")
    t.add(f"{tok}Foot", f"{tok}Leg", f"{side}_ankle")
    t.add(
      f"{tok}Toe", f"{tok}Foot", f"{side}_toe", end=t.beyond(f"{side}_ankle", f"{side}_toe", 0.3)
    )
  t.add("Spine", "Hips", "spine")
  t.add("Spine1", "Spine", point=t.lerp("spine", "chest", 0.5))
  t.add("Spine2", "Spine1", "chest")
  t.add("Neck", "Spine2", "neck")
  t.add("Head", "Neck", "head", end=_head_top(t))
  for side, tok, _ in _sides("Left", "Right"):
    t.add(f"{tok}Shoulder", "Spine2", f"{side}_collar")
    t.add(f"{tok}Arm", f"{tok}Shoulder", f"{side}_shoulder")
    t.add(f"{tok}ForeArm", f"{tok}Arm", f"{side}_elbow")
    t.add(f"{tok}Hand", f"{tok}ForeArm", f"{side}_wrist", end=f"{side}_hand")


def _mixamo(t: _Tree) -> None:
  p = "mixamorig:"
  t.add(f"{p}Hips", None, "pelvis")
  for side, tok, _ in _sides("Left", "Right"):
    t.add(f"{p}{tok}UpLeg", f"{p}Hips", f"{side}_hip")
    t.add(f"{p}{tok}Leg", f"{p}{tok}UpLeg", f"{side}_knee")
    t.add(f"{p}{tok}Foot", f"{p}{tok}Leg", f"{side}_ankle")
    t.add(f"{p}{tok}ToeBase", f"{p}{tok}Foot", f"{side}_toe")
    tip = t.beyond(f"{side}_ankle", f"{side}_toe", 0.3)
    t.add(f"{p}{tok}Toe_End", f"{p}{tok}ToeBase", point=tip, end=tip + np.array([0.01, 0.0, 0.0]))
  t.add(f"{p}Spine", f"{p}Hips", "spine")
  t.add(f"{p}Spine1", f"{p}Spine", point=t.lerp("spine", "chest", 0.5))
  t.add(f"{p}Spine2", f"{p}Spine1", "chest")
  t.add(f"{p}Neck", f"{p}Spine2", "neck")
  t.add(f"{p}Head", f"{p}Neck", "head")
  top = _head_top(t)
  t.add(f"{p}HeadTop_End", f"{p}Head", point=top, end=top + np.array([0.0, 0.0, 0.01]))
  for side, tok, sign in _sides("Left", "Right"):
    t.add(f"{p}{tok}Shoulder", f"{p}Spine2", f"{side}_collar")
    t.add(f"{p}{tok}Arm", f"{p}{tok}Shoulder", f"{side}_shoulder")
    t.add(f"{p}{tok}ForeArm", f"{p}{tok}Arm", f"{side}_elbow")
    t.add(f"{p}{tok}Hand", f"{p}{tok}ForeArm", f"{side}_wrist")
    t.add(f"{p}{tok}HandMiddle1", f"{p}{tok}Hand", f"{side}_hand")
    tip = t.beyond(f"{side}_wrist", f"{side}_hand", 0.4)
    t.add(
      f"{p}{tok}HandMiddle2",
      f"{p}{tok}HandMiddle1",
      point=tip,
      end=tip + (tip - t.rest[f"{side}_hand"]),
    )
    for finger, vec in (("Index1", (0.09, 0.0, 0.0)), ("Thumb1", (0.03, 0.03, 0.0))):
      point = t.at(f"{side}_wrist", vec, sign)
      t.add(
        f"{p}{tok}Hand{finger}",
        f"{p}{tok}Hand",
        point=point,
        end=point + np.array([0.03, 0.0, 0.0]),
      )


def _smpl(t: _Tree) -> None:
  """An AMASS-derived BVH: SMPL's joints under short names, spine2 between spine1 and spine3."""
  t.add("root", None, "pelvis")
  for side, tok, _ in _sides("l", "r"):
    t.add(f"{tok}hip", "root", f"{side}_hip")
    t.add(f"{tok}knee", f"{tok}hip", f"{side}_knee")
    t.add(f"{tok}ankle", f"{tok}knee", f"{side}_ankle")
    t.add(
      f"{tok}foot", f"{tok}ankle", f"{side}_toe", end=t.beyond(f"{side}_ankle", f"{side}_toe", 0.3)
    )
  t.add("spine1", "root", "spine")
  t.add("spine2", "spine1", point=t.lerp("spine", "chest", 0.5))
  t.add("spine3", "spine2", "chest")
  t.add("neck", "spine3", "neck")
  t.add("head", "neck", "head", end=_head_top(t))
  for side, tok, _ in _sides("l", "r"):
    t.add(f"{tok}collar", "spine3", f"{side}_collar")
    t.add(f"{tok}shoulder", f"{tok}collar", f"{side}_shoulder")
    t.add(f"{tok}elbow", f"{tok}shoulder", f"{side}_elbow")
    t.add(f"{tok}wrist", f"{tok}elbow", f"{side}_wrist")
    t.add(
      f"{tok}hand",
      f"{tok}wrist",
      f"{side}_hand",
      end=t.beyond(f"{side}_wrist", f"{side}_hand", 0.4),
    )


def _custom(t: _Tree) -> None:
  """Made-up names no preset knows: `bone_<canonical>`, plus two finger joints."""
  leaves = {j for j in CANONICAL_JOINTS} - {p for p in CANONICAL_PARENTS.values() if p}
  for joint in CANONICAL_JOINTS:
    parent = CANONICAL_PARENTS[joint]
    end = None
    if joint in leaves:
      end = _head_top(t) if joint == "head" else t.rest[joint] + [0.03, 0.0, 0.0]
    t.add(f"bone_{joint}", None if parent is None else f"bone_{parent}", joint, end=end)
  for side, _, sign in _sides("", ""):
    point = t.at(f"{side}_wrist", (0.03, 0.03, 0.0), sign)
    t.add(
      f"bone_{side}_thumb",
      f"bone_{side}_wrist",
      point=point,
      end=point + np.array([0.03, 0.0, 0.0]),
    )


_TREES: dict[str, Callable[[_Tree], None]] = {
  "cmu": _cmu,
  "cmu_daz": _cmu_daz,
  "cmu_3dsmax": _cmu_3dsmax,
  "lafan1": _lafan1,
  "mixamo": _mixamo,
  "smpl": _smpl,
  "custom": _custom,
}

_ROTATION_ORDERS = ("ZYX", "ZXY", "YXZ", "XYZ", "YZX", "XZY")
_JOINT_ORDER = {
  "cmu": "ZYX",
  "cmu_daz": "ZXY",
  "cmu_3dsmax": "YXZ",
  "lafan1": "ZYX",
  "mixamo": "ZXY",
  "smpl": "XYZ",
}
"""Rotation order of non-root joints per naming (`custom` cycles through all six)."""

_ZERO_ROOT_OFFSET = ("cmu", "cmu_daz", "cmu_3dsmax")
"""Namings whose root OFFSET is 0 0 0 (as in the CMU conversions); the others put the pelvis
height there."""


def _amplitude_deg(joint: str) -> float:
  if joint == "pelvis":
    return 8.0
  if joint in ("spine", "chest", "neck", "head") or joint.endswith(("_hip", "_collar")):
    return 10.0
  return 25.0


@dataclass(frozen=True)
class HumanBvh:
  """A human-like clip as a BVH file would hold it, with its canonical ground truth."""

  naming: str
  skeleton: BvhSkeleton
  root_positions: np.ndarray
  """(T, 3) root position channels, file units."""
  euler_deg: np.ndarray
  """(T, J, 3) Euler angles in each joint's rotation order (zeros for non-canonical joints)."""
  frame_time: float
  joint_of: dict[str, str]
  """Canonical joint -> its joint name as `read_bvh` names it (End Sites: '<parent>_end')."""
  rest_positions: np.ndarray
  """(23, 3) canonical rest positions, metres, in `CANONICAL_JOINTS` order."""
  positions: np.ndarray
  """(T, 23, 3) canonical positions per frame, metres, Z up (ground truth)."""
  rotations: np.ndarray
  """(T, 23, 3, 3) global rotation of each canonical joint relative to the rest pose (ground
  truth; a canonical joint written as an End Site can only follow its parent in the file)."""
  unit_scale: float
  """Metres per file unit."""
  axes: np.ndarray
  """M: file vector = M @ canonical vector."""

  @property
  def num_frames(self) -> int:
    return self.root_positions.shape[0]

  def text(self, crlf: bool = False) -> str:
    return bvh_text(self.skeleton, self.root_positions, self.euler_deg, self.frame_time, crlf)

  def write(self, path: str | Path, crlf: bool = False) -> Path:
    return write_bvh(
      path, self.skeleton, self.root_positions, self.euler_deg, self.frame_time, crlf
    )


def canonical_motion(
  frames: int, fps: float, seed: int = 7
) -> tuple[np.ndarray, dict[str, Rotation]]:
  """Root positions (T, 3, canonical metres) and local rotations per canonical joint (relative to
  the canonical parent): the root walks +X at 0.5 m/s with a small bob and sway; every joint turns
  on sinusoids (knees stay bent). The root is not rotated at frame 0."""
  rng = np.random.default_rng(seed)
  time = np.arange(frames) / fps
  omega = 2.0 * np.pi * 1.2
  root = np.stack(
    [0.5 * time, 0.01 * np.sin(omega * time), 0.97 + 0.02 * np.sin(2.0 * omega * time)], axis=-1
  )
  local = {}
  for joint in CANONICAL_JOINTS:
    amplitude = np.radians(_amplitude_deg(joint)) * rng.uniform(-1.0, 1.0, 3)
    phase = 0.0 if joint == "pelvis" else rng.uniform(0.0, 2.0 * np.pi)
    rotvec = amplitude[None] * np.sin(omega * time + phase)[:, None]
    if joint.endswith("_knee"):
      rotvec[:, 1] += np.radians(30.0)  # flexion: the shank swings back about +Y
    local[joint] = Rotation.from_rotvec(rotvec)
  return root, local


def human_bvh(
  naming: str = "cmu",
  unit: str = "m",
  axes: str = "z_up",
  rest: str = "T",
  frames: int = 48,
  fps: float = 60.0,
) -> HumanBvh:
  """The test skeleton and motion under `naming` (a preset name or 'custom'), in `unit` (a key of
  `UNITS`) and axis convention `axes` (a key of `AXES`), with a 'T' or 'A' rest pose."""
  rest_pos = canonical_rest(rest)
  tree = _Tree(rest_pos)
  _TREES[naming](tree)
  nodes = tree.nodes
  index = {n.name: i for i, n in enumerate(nodes)}
  m, u = AXES[axes], UNITS[unit]

  root_pos, local = canonical_motion(frames, fps)

  # Canonical ground truth with a forward kinematics of its own.
  glob: dict[str, np.ndarray] = {}
  truth: dict[str, np.ndarray] = {}
  for joint in CANONICAL_JOINTS:
    parent = CANONICAL_PARENTS[joint]
    mats = local[joint].as_matrix()
    if parent is None:
      glob[joint], truth[joint] = mats, root_pos
    else:
      offset = rest_pos[joint] - rest_pos[parent]
      glob[joint] = glob[parent] @ mats
      truth[joint] = truth[parent] + glob[parent] @ offset

  names, parents, offsets, channels, end_sites = [], [], [], [], {}
  euler = np.zeros((frames, len(nodes), 3))
  joint_of: dict[str, str] = {}
  custom_orders = itertools.cycle(_ROTATION_ORDERS)
  for i, node in enumerate(nodes):
    names.append(node.name)
    is_root = node.parent is None
    parents.append(-1 if is_root else index[node.parent])
    if is_root:
      rel = np.zeros(3) if naming in _ZERO_ROOT_OFFSET else node.point
    else:
      rel = node.point - nodes[index[node.parent]].point
    offsets.append(m @ rel / u)
    order = "ZYX" if is_root else _JOINT_ORDER.get(naming) or next(custom_orders)
    six = is_root or naming == "mixamo"
    channels.append((POSITION_CHANNELS if six else ()) + rotation_channels(order))
    if node.end is not None:
      end_sites[i] = m @ (node.end - node.point) / u
    if node.canonical is not None:
      joint_of[node.canonical] = node.name
      file_rot = Rotation.from_matrix(m @ local[node.canonical].as_matrix() @ m.T)
      euler[:, i] = file_rot.as_euler(order, degrees=True)
    if node.end_canonical is not None:
      joint_of[node.end_canonical] = f"{node.name}_end"
  missing = [j for j in CANONICAL_JOINTS if j not in joint_of]
  assert not missing, f"{naming}: no joint for {missing}"

  skeleton = BvhSkeleton(
    names=tuple(names),
    parents=tuple(parents),
    offsets=np.array(offsets),
    channels=tuple(channels),
    end_sites=end_sites,
  )
  return HumanBvh(
    naming=naming,
    skeleton=skeleton,
    root_positions=root_pos @ m.T / u,
    euler_deg=euler,
    frame_time=1.0 / fps,
    joint_of=joint_of,
    rest_positions=np.array([rest_pos[j] for j in CANONICAL_JOINTS]),
    positions=np.stack([truth[j] for j in CANONICAL_JOINTS], axis=1),
    rotations=np.stack([glob[j] for j in CANONICAL_JOINTS], axis=1),
    unit_scale=u,
    axes=m,
  )
