"""A gamepad `CommandSource` (Linux joystick device, `/dev/input/js*`): no headset, no extra
dependency.

The kernel's joystick API gives 8-byte events (`struct js_event`: u32 time in ms, s16 value,
u8 type (1 button, 2 axis, | 0x80 for the initial state), u8 number). Layout: the Xbox layout of
Linux's xpad driver, which most pads follow (`GamepadLayout` to change it):

  left stick     v_x (up = forward), v_y (left = +)      right stick x   yaw rate (left = +)
  LB or RB held  dead-man: released, the robot holds     A / Y held      base lower / raise
  D-pad          neck yaw / pitch (rate)                  hands          the robot's neutral pose

Targets go through the same `CommandShaper` as the headset's and the keyboard's (smoothing, rate
limits, clipping to the command ranges). `hold` is set while the dead-man is released and when the
device is gone (unplugged: the reader ends); the velocity goes to zero at once.
"""

from __future__ import annotations

import contextlib
import struct
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import BinaryIO

import numpy as np

from cwi.deploy.commands import DeployCommand
from cwi.deploy.teleop.mapping import (
  CommandShaper,
  Targets,
  TeleopConfig,
  apply_deadzone,
  stick_to_range,
)

JS_EVENT = struct.Struct("<IhBB")
"""struct js_event: time (ms), value, type, number."""
JS_BUTTON, JS_AXIS, JS_INIT = 0x01, 0x02, 0x80
AXIS_FULL = 32767.0
HEAD_RATE = 0.8
"""Neck speed at full D-pad deflection (rad/s)."""


@dataclass(frozen=True)
class GamepadLayout:
  """Axis and button numbers of the pad (defaults: Linux xpad's Xbox layout)."""

  left_x: int = 0
  left_y: int = 1
  right_x: int = 3
  dpad_x: int = 6
  dpad_y: int = 7
  lower: int = 0
  """A."""
  raise_: int = 3
  """Y."""
  deadman: tuple[int, ...] = (4, 5)
  """LB, RB: either one held."""


@dataclass
class PadState:
  axes: dict[int, float] = field(default_factory=dict)
  """Axis number -> value in [-1, 1]."""
  buttons: dict[int, bool] = field(default_factory=dict)


def apply_event(state: PadState, raw: bytes) -> None:
  """Update `state` with one 8-byte js_event (initial-state events included)."""
  _, value, kind, number = JS_EVENT.unpack(raw)
  kind &= ~JS_INIT
  if kind == JS_AXIS:
    state.axes[number] = max(-1.0, min(1.0, value / AXIS_FULL))
  elif kind == JS_BUTTON:
    state.buttons[number] = value != 0


def pad_targets(
  state: PadState, config: TeleopConfig, layout: GamepadLayout, head: np.ndarray
) -> Targets | None:
  """What the pad asks for (None: the dead-man is released, hold); `head` is the neck target,
  which the source moves with the D-pad."""
  if not any(state.buttons.get(b, False) for b in layout.deadman):
    return None

  def stick(axis: int) -> float:
    return apply_deadzone(state.axes.get(axis, 0.0), config.deadzone)

  r = config.ranges
  # Joystick y grows downward and x rightward; the robot's +x is forward, +y and +yaw left.
  velocity = np.array(
    [
      stick_to_range(-stick(layout.left_y), *r["lin_vel_x"]),
      stick_to_range(-stick(layout.left_x), *r["lin_vel_y"]),
      stick_to_range(-stick(layout.right_x), *r["ang_vel_z"]),
    ]
  )
  rate = config.height_rate * (
    float(state.buttons.get(layout.raise_, False)) - float(state.buttons.get(layout.lower, False))
  )
  hands = config.neutral_hand_keypoints
  return Targets(velocity=velocity, head=head, hands=hands, height_rate=rate)


class GamepadSource:
  """Events from a joystick device (or any binary stream of js_events) as a `CommandSource`."""

  def __init__(
    self,
    config: TeleopConfig,
    device: str | Path | BinaryIO = "/dev/input/js0",
    layout: GamepadLayout | None = None,
  ) -> None:
    self.config = config
    self.layout = layout or GamepadLayout()
    if isinstance(device, str | Path):
      path = Path(device)
      if not path.exists():
        raise FileNotFoundError(f"gamepad: no joystick device {path} (plug a pad in, or --device)")
      self._stream: BinaryIO = open(path, "rb", buffering=0)  # noqa: SIM115 (the reader owns it)
      self.name = str(path)
    else:
      self._stream, self.name = device, "stream"
    self._lock = threading.Lock()
    self._state = PadState()
    self._connected = True
    self._shaper = CommandShaper(config)
    self._head = config.neutral_head.copy()
    self._last_poll: float | None = None
    self._thread = threading.Thread(target=self._read, name="cwi-gamepad", daemon=True)
    self._thread.start()

  def _read(self) -> None:
    try:
      while True:
        raw = self._stream.read(JS_EVENT.size)
        if not raw or len(raw) < JS_EVENT.size:
          break
        with self._lock:
          apply_event(self._state, raw)
    except (OSError, ValueError):
      pass
    with self._lock:
      self._connected = False

  def command(self, t: float) -> DeployCommand:
    with self._lock:
      dt = 0.0 if self._last_poll is None else max(0.0, t - self._last_poll)
      self._last_poll = t
      state = PadState(dict(self._state.axes), dict(self._state.buttons))
      connected = self._connected
    targets = pad_targets(state, self.config, self.layout, self._head) if connected else None
    if targets is not None and len(self._head):
      lo, hi = self.config.head_limits[:, 0], self.config.head_limits[:, 1]
      self._head = np.clip(self._head + dt * HEAD_RATE * self._dpad(state), lo, hi)
      targets = replace(targets, head=self._head)
    loco, head, hands = self._shaper.step(dt, targets)
    if not connected:
      status = f"hold: gamepad {self.name} disconnected"
    elif targets is None:
      status = "hold: dead-man released (hold LB or RB)"
    else:
      status = "gamepad"
    return DeployCommand(loco, head, hands, hold=targets is None, status=status)

  def _dpad(self, state: PadState) -> np.ndarray:
    """Neck rate direction per head joint from the D-pad (left = +yaw, up = -pitch: look up)."""
    yaw = -state.axes.get(self.layout.dpad_x, 0.0)
    pitch = state.axes.get(self.layout.dpad_y, 0.0)
    return np.array(
      [yaw if "yaw" in n else pitch if "pitch" in n else 0.0 for n in self.config.head_joints]
    )

  def close(self) -> None:
    with contextlib.suppress(OSError):
      self._stream.close()
