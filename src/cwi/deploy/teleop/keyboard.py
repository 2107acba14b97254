"""A keyboard `CommandSource`, to drive the student without a headset.

w/s: v_x up/down, a/d: v_y left/right, q/e: yaw rate left/right, r/f: base height up/down,
arrows: neck (left/right yaw, up/down pitch), space: stop (zero velocities), c: centre the neck.
Each press steps the target; the targets go through the same `CommandShaper` as the headset's
(smoothing, rate limits, clipping). The hands stay at the robot's nominal keypoints. stdin is
read in cbreak mode when it is a TTY (restored on close), else as it comes (pipes, tests).
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
from dataclasses import dataclass, replace
from typing import IO

import numpy as np

from cwi.deploy.commands import DeployCommand
from cwi.deploy.teleop.mapping import CommandShaper, Targets, TeleopConfig

VELOCITY_STEP = 0.1
"""m/s per press of w/s/a/d."""
YAW_STEP = 0.2
"""rad/s per press of q/e."""
HEIGHT_STEP = 0.05
"""m per press of r/f."""
HEAD_STEP = 0.1
"""rad per arrow press."""

ARROWS = {"\x1b[A": "up", "\x1b[B": "down", "\x1b[C": "right", "\x1b[D": "left"}


@dataclass(frozen=True)
class KeyState:
  """The keyboard's targets."""

  velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
  height: float = 0.0
  head_yaw: float = 0.0
  head_pitch: float = 0.0


def initial_key_state(config: TeleopConfig) -> KeyState:
  return KeyState(height=config.initial_height)


def key_command(key: str, state: KeyState, config: TeleopConfig) -> KeyState:
  """The state after one key (a character or an arrow name), clipped to the command ranges
  and the neck's range; unknown keys change nothing."""
  vx, vy, wz = state.velocity
  height, yaw, pitch = state.height, state.head_yaw, state.head_pitch
  steps = {
    "w": (VELOCITY_STEP, 0, 0, 0),
    "s": (-VELOCITY_STEP, 0, 0, 0),
    "a": (0, VELOCITY_STEP, 0, 0),
    "d": (0, -VELOCITY_STEP, 0, 0),
    "q": (0, 0, YAW_STEP, 0),
    "e": (0, 0, -YAW_STEP, 0),
    "r": (0, 0, 0, HEIGHT_STEP),
    "f": (0, 0, 0, -HEIGHT_STEP),
  }
  if key.lower() in steps:
    dx, dy, dw, dh = steps[key.lower()]
    vx, vy, wz, height = vx + dx, vy + dy, wz + dw, height + dh
  elif key == " ":
    vx = vy = wz = 0.0
  elif key == "left":
    yaw += HEAD_STEP
  elif key == "right":
    yaw -= HEAD_STEP
  elif key == "up":
    pitch -= HEAD_STEP
  elif key == "down":
    pitch += HEAD_STEP
  elif key == "c":
    yaw = pitch = 0.0
  else:
    return state
  r = config.ranges
  clipped = [float(np.clip(v, *r[n])) for v, n in ((vx, "lin_vel_x"), (vy, "lin_vel_y"))]
  wz = float(np.clip(wz, *r["ang_vel_z"]))
  height = float(np.clip(height, *r["base_height"]))
  # Values that float sums leave a hair off zero (0.1 + 0.2 - 0.3) snap back to it.
  velocity = tuple(0.0 if abs(v) < 1e-9 else round(v, 6) for v in (*clipped, wz))
  yaw, pitch = _clip_head(config, yaw, pitch)
  return replace(state, velocity=velocity, height=round(height, 6), head_yaw=yaw, head_pitch=pitch)


def _clip_head(config: TeleopConfig, yaw: float, pitch: float) -> tuple[float, float]:
  for i, name in enumerate(config.head_joints):
    lo, hi = config.head_limits[i]
    if "yaw" in name:
      yaw = float(np.clip(yaw, lo, hi))
    elif "pitch" in name:
      pitch = float(np.clip(pitch, lo, hi))
  if not any("yaw" in n for n in config.head_joints):
    yaw = 0.0
  if not any("pitch" in n for n in config.head_joints):
    pitch = 0.0
  return round(yaw, 6), round(pitch, 6)


def key_targets(state: KeyState, config: TeleopConfig) -> Targets:
  angles = {"yaw": state.head_yaw, "pitch": state.head_pitch}
  head = np.array(
    [next((a for k, a in angles.items() if k in name), 0.0) for name in config.head_joints]
  )
  return Targets(
    velocity=np.array(state.velocity),
    head=head,
    hands=config.neutral_hand_keypoints,
    height=state.height,
  )


def split_keys(buffer: str) -> tuple[list[str], str]:
  """Keys in typed text (arrow escape sequences as 'up'/'down'/'left'/'right'), and the
  unfinished rest (an escape sequence cut in two)."""
  keys: list[str] = []
  i = 0
  while i < len(buffer):
    if buffer[i] == "\x1b":
      chunk = buffer[i : i + 3]
      if chunk in ARROWS:
        keys.append(ARROWS[chunk])
        i += 3
        continue
      if len(chunk) < 3 and "\x1b[".startswith(chunk):
        return keys, buffer[i:]
      i += 1  # a lone escape or an unknown sequence: skipped
      continue
    keys.append(buffer[i])
    i += 1
  return keys, ""


class KeyboardSource:
  """Keys from a stream (default stdin) as a `CommandSource`; `hold` never set (the operator is
  at the keyboard), `status` names the keys."""

  def __init__(self, config: TeleopConfig, stream: IO[str] | None = None) -> None:
    self.config = config
    self._stream = stream if stream is not None else sys.stdin
    self._lock = threading.Lock()
    self._state = initial_key_state(config)
    self._shaper = CommandShaper(config)
    self._last_poll: float | None = None
    self._closed = threading.Event()
    self._restore = None
    if self._stream.isatty():
      import termios
      import tty

      fd = self._stream.fileno()
      saved = termios.tcgetattr(fd)
      tty.setcbreak(fd)
      self._restore = lambda: termios.tcsetattr(fd, termios.TCSADRAIN, saved)
      atexit.register(self.close)  # never leave the terminal in cbreak mode
    self._thread = threading.Thread(target=self._read, name="cwi-keyboard", daemon=True)
    self._thread.start()

  @property
  def state(self) -> KeyState:
    with self._lock:
      return self._state

  def press(self, key: str) -> None:
    with self._lock:
      self._state = key_command(key, self._state, self.config)

  def _read(self) -> None:
    rest = ""
    while not self._closed.is_set():
      try:
        if self._stream.isatty():
          chunk = os.read(self._stream.fileno(), 16).decode(errors="ignore")
        else:
          chunk = self._stream.read(1)
      except (OSError, ValueError):
        return
      if not chunk:
        return
      keys, rest = split_keys(rest + chunk)
      for key in keys:
        self.press(key)

  def command(self, t: float) -> DeployCommand:
    with self._lock:
      dt = 0.0 if self._last_poll is None else t - self._last_poll
      self._last_poll = t
      state = self._state
      loco, head, hands = self._shaper.step(dt, key_targets(state, self.config))
    return DeployCommand(
      loco=loco,
      head=head,
      hand_keypoints=hands,
      status="keyboard: w/s a/d q/e r/f arrows, space stop",
      extra={"target": [*state.velocity, state.height]},
    )

  def close(self) -> None:
    self._closed.set()
    if self._restore is not None:
      self._restore()
      self._restore = None
