"""The teleop WebSocket protocol: the messages the page sends, validated field by field.

Every message is one JSON text frame, at most `MAX_MESSAGE_BYTES`, with `"v": PROTOCOL_VERSION`
and a `"type"`:

- `xr` (one per XR frame, at the display rate)::

    {"v": 1, "type": "xr", "t": 12.345,
     "head":  {"pos": [x, y, z], "quat": [x, y, z, w]},
     "left":  {"pos": [3], "quat": [4], "buttons": [b0, ...], "axes": [a0, ...]} | null,
     "right": {...} | null}

  Poses are WebXR's, in the `local-floor` reference space: metres, y up, -z forward at session
  start, quaternions in WebXR's (x, y, z, w) order (not MuJoCo's w-first). `head` is the viewer
  pose, `left` / `right` the controllers' grip poses (null while a controller is not tracked).
  `buttons` are the xr-standard gamepad button values in [0, 1] (0 trigger, 1 squeeze, 3
  thumbstick press, 4 A/X, 5 B/Y), `axes` the gamepad axes in [-1, 1] (2, 3: thumbstick x, y).
  `t` is the send time on the page's monotonic clock (s; `performance.now()`'s timeline): the
  server times its watchdog by it, so a frame that waited in a backlog counts as old as it is
  (the server learns the clocks' offset per connection; see `server.ClientClock`).
- `calibrate`: ``{"v": 1, "type": "calibrate"}``: calibrate on the next `xr` frame.

The server answers with `status` frames (about 10 Hz: hold state, counters, the last command)
and one `error` frame per rejected message (`{"type": "error", "field": ..., "error": ...}`).
Anything else (binary frames, bad JSON, wrong types, NaN/inf, sizes, ranges) is rejected with a
`MessageError` naming the field and what was expected, so one bad frame never reaches the
mapping and the sender learns why.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

PROTOCOL_VERSION = 1
MAX_MESSAGE_BYTES = 16 * 1024
"""A full xr frame is about 600 bytes; anything far larger is a bug or an attack."""
MAX_BUTTONS = 16
MAX_AXES = 8
MAX_ABS_POSITION = 20.0
"""Metres from the reference-space origin: a room, with margin."""
MAX_ABS_TIME = 1.0e7
QUAT_NORM_RANGE = (0.5, 1.5)
"""Quaternions are renormalised; one far from unit length is not a rotation someone meant."""


class MessageError(ValueError):
  """A rejected message: `field` is the JSON path of the offending value ('' for the frame)."""

  def __init__(self, field: str, expected: str) -> None:
    self.field = field
    self.expected = expected
    super().__init__(f"{field or 'message'}: {expected}")


@dataclass(frozen=True)
class Pose:
  pos: np.ndarray
  """(3,) position (m), WebXR axes."""
  quat: np.ndarray
  """(4,) unit quaternion (x, y, z, w), WebXR axes."""


@dataclass(frozen=True)
class Controller:
  pose: Pose
  buttons: tuple[float, ...]
  axes: tuple[float, ...]

  def button(self, index: int) -> float:
    return self.buttons[index] if index < len(self.buttons) else 0.0

  @property
  def stick(self) -> tuple[float, float]:
    """Thumbstick (x right, y down) per xr-standard: axes 2, 3; browsers with only two axes
    report the stick as 0, 1."""
    if len(self.axes) >= 4:
      return self.axes[2], self.axes[3]
    if len(self.axes) >= 2:
      return self.axes[0], self.axes[1]
    return 0.0, 0.0


@dataclass(frozen=True)
class XrFrame:
  t: float
  head: Pose
  left: Controller | None
  right: Controller | None


@dataclass(frozen=True)
class Calibrate:
  pass


Message = XrFrame | Calibrate


def _reject_constant(name: str) -> Any:
  raise MessageError("", f"JSON constant {name} is not allowed (finite numbers only)")


def parse_message(raw: str | bytes | bytearray | memoryview) -> Message:
  """The message in one WebSocket frame, or MessageError."""
  return validate_message(decode_message(raw))


def decode_message(raw: str | bytes | bytearray | memoryview) -> Any:
  """The JSON value in one WebSocket frame (not validated yet), or MessageError."""
  if not isinstance(raw, str):
    raise MessageError("", "a JSON text frame (binary frames are not accepted)")
  if len(raw) > MAX_MESSAGE_BYTES:  # chars <= bytes; the encoded check follows
    raise MessageError("", f"at most {MAX_MESSAGE_BYTES} bytes, got {len(raw)} characters")
  if len(raw.encode("utf-8", errors="replace")) > MAX_MESSAGE_BYTES:
    raise MessageError("", f"at most {MAX_MESSAGE_BYTES} bytes")
  try:
    data = json.loads(raw, parse_constant=_reject_constant)
  except MessageError:
    raise
  except (ValueError, RecursionError) as error:
    raise MessageError("", f"valid JSON ({type(error).__name__}: {str(error)[:80]})") from None
  return data


def frame_time(data: Any) -> float | None:
  """The `t` of a decoded xr message when it is a valid one, else None: a cheap look before the
  full validation, so the server can drop a stale frame of a backlog without validating it."""
  if not isinstance(data, dict) or data.get("type") != "xr" or data.get("v") != PROTOCOL_VERSION:
    return None
  t = data.get("t")
  if isinstance(t, bool) or not isinstance(t, int | float):
    return None
  t = float(t)
  return t if math.isfinite(t) and abs(t) <= MAX_ABS_TIME else None


def validate_message(data: Any) -> Message:
  """A decoded JSON value as a Message, or MessageError."""
  obj = _object(data, "", {"v", "type", "t", "head", "left", "right"})
  version = obj.get("v")
  if type(version) is not int or version != PROTOCOL_VERSION:
    raise MessageError("v", f"protocol version {PROTOCOL_VERSION}, got {_short(version)}")
  kind = obj.get("type")
  if kind == "calibrate":
    extra = set(obj) - {"v", "type"}
    if extra:
      raise MessageError(sorted(extra)[0], "no such field in a calibrate message")
    return Calibrate()
  if kind != "xr":
    raise MessageError("type", f"'xr' or 'calibrate', got {_short(kind)}")
  for key in ("t", "head", "left", "right"):
    if key not in obj:
      raise MessageError(key, "required in an xr message")
  t = _number(obj["t"], "t", -MAX_ABS_TIME, MAX_ABS_TIME)
  return XrFrame(
    t=t,
    head=_pose(_object(obj["head"], "head", {"pos", "quat"}), "head"),
    left=_controller(obj["left"], "left"),
    right=_controller(obj["right"], "right"),
  )


def _short(value: Any) -> str:
  text = repr(value)
  return text if len(text) <= 40 else text[:37] + "..."


def _object(value: Any, field: str, allowed: set[str]) -> dict:
  if not isinstance(value, dict):
    raise MessageError(field, f"a JSON object, got {type(value).__name__}")
  for key in value:
    if key not in allowed:
      path = f"{field}.{key}" if field else str(key)
      raise MessageError(path[:60], f"no such field (allowed: {', '.join(sorted(allowed))})")
  return value


def _number(value: Any, field: str, lo: float, hi: float) -> float:
  # bool is an int in Python; true/false is not a number here.
  if isinstance(value, bool) or not isinstance(value, int | float):
    raise MessageError(field, f"a number, got {type(value).__name__}")
  number = float(value) if abs(value) < 1e300 else math.inf
  if not math.isfinite(number):
    raise MessageError(field, "a finite number")
  if not lo <= number <= hi:
    raise MessageError(field, f"a number in [{lo:g}, {hi:g}], got {number:g}")
  return number


def _numbers(
  value: Any, field: str, lo: float, hi: float, size: int | None = None, max_size: int = 0
) -> tuple[float, ...]:
  if not isinstance(value, list):
    raise MessageError(field, f"an array of numbers, got {type(value).__name__}")
  if size is not None and len(value) != size:
    raise MessageError(field, f"{size} numbers, got {len(value)}")
  if size is None and len(value) > max_size:
    raise MessageError(field, f"at most {max_size} numbers, got {len(value)}")
  return tuple(_number(x, f"{field}[{i}]", lo, hi) for i, x in enumerate(value))


def _pose(obj: dict, field: str) -> Pose:
  for key in ("pos", "quat"):
    if key not in obj:
      raise MessageError(f"{field}.{key}", "required")
  pos = _numbers(obj["pos"], f"{field}.pos", -MAX_ABS_POSITION, MAX_ABS_POSITION, size=3)
  quat = np.asarray(_numbers(obj["quat"], f"{field}.quat", -2.0, 2.0, size=4))
  norm = float(np.linalg.norm(quat))
  if not QUAT_NORM_RANGE[0] <= norm <= QUAT_NORM_RANGE[1]:
    raise MessageError(f"{field}.quat", f"a unit quaternion (x, y, z, w), got norm {norm:.3g}")
  return Pose(np.asarray(pos), quat / norm)


def _controller(value: Any, field: str) -> Controller | None:
  if value is None:
    return None
  obj = _object(value, field, {"pos", "quat", "buttons", "axes"})
  for key in ("buttons", "axes"):
    if key not in obj:
      raise MessageError(f"{field}.{key}", "required")
  return Controller(
    pose=_pose(obj, field),
    buttons=_numbers(obj["buttons"], f"{field}.buttons", 0.0, 1.0, max_size=MAX_BUTTONS),
    axes=_numbers(obj["axes"], f"{field}.axes", -1.0, 1.0, max_size=MAX_AXES),
  )
