"""BVH reader: any hierarchy, any channel and rotation order, End Sites, LF or CRLF line endings.

This module parses a file into its skeleton and per-frame channels and runs forward kinematics in
the file's own units and axes. Turning that into a canonical `HumanMotion` (metres, Z-up, canonical
joint names via presets) is the next layer (issue 3, not yet written).

Conventions of the format, as exporters use them: a joint's rotation channels are intrinsic Euler
angles in degrees applied in the listed order (`Zrotation Yrotation Xrotation` means R = Rz Ry Rx);
a joint with position channels takes them as its translation from the parent (replacing its
OFFSET); End Sites become leaf joints named `<parent>_end` with no channels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cwi.geometry import matrix_to_wxyz
from cwi.motion.human import FPS_RANGE, MotionFormatError, plausible_frame_time
from cwi.motion.kinematics import chain_forward_kinematics

_ROTATION_CHANNELS = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
_POSITION_CHANNELS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}


class BvhFormatError(MotionFormatError):
  """A BVH file that cannot be read; the message names the file, the line and what was expected."""


@dataclass(frozen=True)
class BvhClip:
  """A parsed BVH file. Joint arrays are in file order (parents before children)."""

  path: Path
  joint_names: tuple[str, ...]
  parents: tuple[int, ...]
  """Index of each joint's parent; -1 for the root."""
  offsets: np.ndarray
  """(J, 3) rest translation of each joint from its parent, file units."""
  rotation_orders: tuple[str, ...]
  """Intrinsic Euler order per joint ('ZYX', ...); '' for joints without rotation channels."""
  rotations_deg: np.ndarray
  """(T, J, 3) Euler angles in each joint's rotation order (zeros where a joint has none)."""
  translations: np.ndarray
  """(T, J, 3) per-frame translation from the parent (the OFFSET unless position channels exist)."""
  frame_time: float
  """Seconds per frame."""

  @property
  def num_frames(self) -> int:
    return self.rotations_deg.shape[0]

  @property
  def fps(self) -> float:
    return 1.0 / self.frame_time

  def is_end_site(self, joint: int) -> bool:
    return self.joint_names[joint].endswith("_end") and self.rotation_orders[joint] == ""

  def local_matrices(self) -> np.ndarray:
    """(T, J, 3, 3) local rotation matrices (identity for joints without rotation channels)."""
    t, j = self.num_frames, len(self.joint_names)
    out = np.tile(np.eye(3), (t, j, 1, 1))
    for order in set(self.rotation_orders) - {""}:
      cols = [i for i, o in enumerate(self.rotation_orders) if o == order]
      out[:, cols] = euler_matrices(self.rotations_deg[:, cols], order)
    return out

  def forward_kinematics_matrices(self) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions (T, J, 3) in file units and rotation matrices (T, J, 3, 3)."""
    return chain_forward_kinematics(self.parents, self.translations, self.local_matrices())

  def forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions (T, J, 3) in file units and global rotations (T, J, 4) wxyz."""
    pos, rot = self.forward_kinematics_matrices()
    return pos, matrix_to_wxyz(rot)


_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}


def euler_matrices(angles_deg: np.ndarray, order: str) -> np.ndarray:
  """(..., 3, 3) = R_a(angle0) R_b(angle1) R_c(angle2) for intrinsic order 'abc' (e.g. 'ZYX'):
  BVH's convention, as scipy's `Rotation.from_euler` with upper-case axes (tested against it)."""
  rad = np.radians(angles_deg)
  result = None
  for k, axis in enumerate(order):
    c, s = np.cos(rad[..., k]), np.sin(rad[..., k])
    m = np.zeros((*rad.shape[:-1], 3, 3))
    i = _AXIS_INDEX[axis]
    j, k2 = (i + 1) % 3, (i + 2) % 3
    m[..., i, i] = 1.0
    m[..., j, j] = c
    m[..., k2, k2] = c
    m[..., j, k2] = -s
    m[..., k2, j] = s
    result = m if result is None else result @ m
  if result is None:
    raise ValueError("euler_matrices: an empty axis order")
  return result


class _Tokens:
  """Whitespace tokens with their line numbers, for error messages."""

  def __init__(self, path: Path, lines: list[str]) -> None:
    self.path = path
    self.items = [(tok, n) for n, line in enumerate(lines, start=1) for tok in line.split()]
    self.i = 0

  def line(self) -> int:
    return self.items[min(self.i, len(self.items) - 1)][1] if self.items else 0

  def fail(self, expected: str) -> BvhFormatError:
    found = self.items[self.i][0] if self.i < len(self.items) else "end of file"
    return BvhFormatError(f"{self.path}: line {self.line()}: expected {expected}, found '{found}'")

  def next(self, expected: str = "a token") -> str:
    if self.i >= len(self.items):
      raise self.fail(expected)
    tok = self.items[self.i][0]
    self.i += 1
    return tok

  def expect(self, word: str) -> None:
    if self.i >= len(self.items) or self.items[self.i][0] != word:
      raise self.fail(f"'{word}'")
    self.i += 1

  def number(self, what: str) -> float:
    tok = self.next(what)
    try:
      return float(tok)
    except ValueError:
      self.i -= 1
      raise self.fail(what) from None


def read_bvh(path: str | Path) -> BvhClip:
  """Parse a BVH file (hierarchy and motion)."""
  path = Path(path)
  try:
    text = path.read_text(encoding="utf-8", errors="replace")
  except OSError as err:
    raise BvhFormatError(f"{path}: cannot read the file ({err.strerror})") from err
  # The hierarchy and the MOTION header go through the tokenizer (line numbers for errors); the
  # frame values, nearly all of a file, are split and converted in one go.
  lines = text.splitlines()
  header_end = next(
    (n + 1 for n, line in enumerate(lines) if line.lstrip().startswith("Frame Time:")), len(lines)
  )
  tokens = _Tokens(path, lines[:header_end])
  motion_lines = lines[header_end:]
  names: list[str] = []
  parents: list[int] = []
  offsets: list[tuple[float, float, float]] = []
  channels: list[list[str]] = []

  def parse_joint(parent: int, is_end: bool) -> None:
    if is_end:
      tokens.expect("Site")
      name = f"{names[parent]}_end"
    else:
      name = tokens.next("a joint name")
    if name in names:
      raise BvhFormatError(f"{path}: line {tokens.line()}: joint name '{name}' appears twice")
    index = len(names)
    names.append(name)
    parents.append(parent)
    tokens.expect("{")
    tokens.expect("OFFSET")
    offsets.append(tuple(tokens.number("an OFFSET value") for _ in range(3)))  # type: ignore[arg-type]
    joint_channels: list[str] = []
    if not is_end:
      tokens.expect("CHANNELS")
      count_tok = tokens.next("a channel count")
      if not count_tok.isdigit():
        tokens.i -= 1
        raise tokens.fail("a channel count")
      for _ in range(int(count_tok)):
        ch = tokens.next("a channel name")
        if ch not in _ROTATION_CHANNELS and ch not in _POSITION_CHANNELS:
          tokens.i -= 1
          raise tokens.fail("a channel name (X/Y/Z position or rotation)")
        joint_channels.append(ch)
    channels.append(joint_channels)
    while True:
      tok = tokens.next("'JOINT', 'End' or '}'")
      if tok == "}":
        return
      if tok == "JOINT" and not is_end:
        parse_joint(index, False)
      elif tok == "End" and not is_end:
        parse_joint(index, True)
      else:
        tokens.i -= 1
        raise tokens.fail("'JOINT', 'End' or '}'")

  tokens.expect("HIERARCHY")
  tokens.expect("ROOT")
  parse_joint(-1, False)
  if tokens.i < len(tokens.items) and tokens.items[tokens.i][0] == "ROOT":
    raise BvhFormatError(
      f"{path}: line {tokens.line()}: files with several ROOTs are not supported"
    )
  tokens.expect("MOTION")
  tokens.expect("Frames:")
  num_frames_tok = tokens.next("a frame count")
  if not num_frames_tok.isdigit():
    tokens.i -= 1
    raise tokens.fail("a frame count")
  num_frames = int(num_frames_tok)
  tokens.expect("Frame")
  tokens.expect("Time:")
  frame_time = tokens.number("the frame time in seconds")
  if not frame_time > 0:
    raise BvhFormatError(f"{path}: Frame Time must be positive, got {frame_time}")
  if not plausible_frame_time(frame_time):
    # A damaged header, found here rather than by a resampling that asks for billions of frames.
    raise BvhFormatError(
      f"{path}: line {tokens.line()}: Frame Time: {frame_time:g} s ({1.0 / frame_time:g} fps), "
      f"expected a frame rate of {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} fps (a frame time of "
      f"{1.0 / FPS_RANGE[1]:g} to {1.0 / FPS_RANGE[0]:g} s)"
    )

  width = sum(len(c) for c in channels)
  # One frame per line. A total count alone would take a value missing on one line and an extra
  # one on another for a good file, with every channel between them shifted.
  leftover = [v for v, _ in tokens.items[tokens.i :]]  # values on the Frame Time line, if any
  rows = [(header_end, leftover)] if leftover else []
  rows += [(n, line.split()) for n, line in enumerate(motion_lines, start=header_end + 1)]
  rows = [(n, row) for n, row in rows if row]
  wrong = next(((n, len(row)) for n, row in rows if len(row) != width), None)
  values = [v for _, row in rows for v in row]
  if len(values) != num_frames * width:
    at = f"; line {wrong[0]}: {wrong[1]} values, expected {width}" if wrong else ""
    raise BvhFormatError(
      f"{path}: MOTION has {len(values)} values, expected Frames ({num_frames}) x channels "
      f"({width}) = {num_frames * width}{at}"
    )
  if wrong is not None:
    raise BvhFormatError(
      f"{path}: line {wrong[0]}: {wrong[1]} values, expected {width} (one frame per line, a "
      f"value for each channel of the HIERARCHY)"
    )
  try:
    data = np.array(values, dtype=np.float64).reshape(num_frames, width)
  except ValueError:
    index = next(i for i, v in enumerate(values) if not _is_float(v))
    raise BvhFormatError(
      f"{path}: line {rows[index // width][0]}: expected a number, found '{values[index]}'"
    ) from None
  if not np.all(np.isfinite(data)):
    index = int(np.flatnonzero(~np.isfinite(data.ravel()))[0])
    raise BvhFormatError(
      f"{path}: line {rows[index // width][0]}: expected a finite number, found '{values[index]}'"
    )

  num_joints = len(names)
  offsets_arr = np.asarray(offsets, dtype=float)
  rotations = np.zeros((num_frames, num_joints, 3))
  translations = np.repeat(offsets_arr[None], num_frames, axis=0)
  orders: list[str] = []
  column = 0
  for j, joint_channels in enumerate(channels):
    order = ""
    for ch in joint_channels:
      if ch in _ROTATION_CHANNELS:
        rotations[:, j, len(order)] = data[:, column]
        order += _ROTATION_CHANNELS[ch]
      else:
        translations[:, j, _POSITION_CHANNELS[ch]] = data[:, column]
      column += 1
    if order and (len(order) != 3 or len(set(order)) != 3):
      raise BvhFormatError(
        f"{path}: joint '{names[j]}' has rotation channels {order}; expected all three of X, Y, Z"
      )
    orders.append(order)
  return BvhClip(
    path=path,
    joint_names=tuple(names),
    parents=tuple(parents),
    offsets=offsets_arr,
    rotation_orders=tuple(orders),
    rotations_deg=rotations,
    translations=translations,
    frame_time=frame_time,
  )


def _is_float(token: str) -> bool:
  try:
    float(token)
  except ValueError:
    return False
  return True
