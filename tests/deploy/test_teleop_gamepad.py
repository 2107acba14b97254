"""The gamepad source on a stream of Linux js_events (what /dev/input/js* gives): sticks drive the
velocities within the command ranges, the dead-man gates everything, A/Y move the height, and an
unplugged pad holds."""

from __future__ import annotations

import itertools
import os
import time

import numpy as np
import pytest

from cwi.deploy.teleop.gamepad import (
  JS_AXIS,
  JS_BUTTON,
  JS_EVENT,
  JS_INIT,
  GamepadLayout,
  GamepadSource,
  PadState,
  apply_event,
  pad_targets,
)
from cwi.deploy.teleop.mapping import TeleopConfig
from cwi.deploy.teleop.testing import synthetic_metadata

PAD = GamepadLayout()


def event(kind: int, number: int, value: int) -> bytes:
  return JS_EVENT.pack(0, value, kind, number)


def wait_until_read(source: GamepadSource, axis: int, timeout: float = 5.0) -> None:
  """Until the source's reader thread has taken the events written so far (up to `axis`)."""
  deadline = time.monotonic() + timeout
  while axis not in source._state.axes:
    assert time.monotonic() < deadline, "the gamepad reader took no event"
    time.sleep(0.005)


@pytest.fixture
def config() -> TeleopConfig:
  return TeleopConfig.from_metadata(synthetic_metadata())


def test_events_update_the_pad_state() -> None:
  state = PadState()
  apply_event(state, event(JS_AXIS | JS_INIT, PAD.left_y, -32767))
  apply_event(state, event(JS_BUTTON, PAD.deadman[0], 1))
  assert state.axes[PAD.left_y] == -1.0 and state.buttons[PAD.deadman[0]]
  apply_event(state, event(JS_BUTTON, PAD.deadman[0], 0))
  assert not state.buttons[PAD.deadman[0]]


def test_sticks_map_to_the_command_ranges_only_with_the_dead_man(config) -> None:
  head = config.neutral_head
  pushed = PadState(axes={PAD.left_y: -1.0, PAD.left_x: 1.0, PAD.right_x: -1.0})
  assert pad_targets(pushed, config, PAD, head) is None  # dead-man released: hold
  pushed.buttons[PAD.deadman[1]] = True
  targets = pad_targets(pushed, config, PAD, head)
  r = config.ranges
  # Full forward, full right, full left turn: the ends of the (possibly asymmetric) ranges.
  np.testing.assert_allclose(
    targets.velocity, [r["lin_vel_x"][1], r["lin_vel_y"][0], r["ang_vel_z"][1]]
  )
  small = PadState(axes={PAD.left_y: -0.5 * config.deadzone}, buttons={PAD.deadman[0]: True})
  assert not pad_targets(small, config, PAD, head).velocity.any()  # inside the deadzone
  up = PadState(buttons={PAD.deadman[0]: True, PAD.raise_: True})
  assert pad_targets(up, config, PAD, head).height_rate == config.height_rate


def test_the_source_follows_the_pad_and_holds_when_it_is_unplugged(config) -> None:
  read_fd, write_fd = os.pipe()
  source = GamepadSource(config, os.fdopen(read_fd, "rb", buffering=0))
  try:
    first = source.command(0.0)
    assert first.hold and "dead-man" in first.status
    os.write(write_fd, event(JS_BUTTON, PAD.deadman[0], 1) + event(JS_AXIS, PAD.left_y, -32767))
    wait_until_read(source, PAD.left_y)
    commands = [source.command(0.02 * k) for k in range(1, 150)]
    assert not commands[-1].hold and commands[-1].status == "gamepad"
    assert commands[-1].loco[0] == pytest.approx(config.ranges["lin_vel_x"][1], rel=1e-3)
    assert all(b.loco[0] >= a.loco[0] for a, b in itertools.pairwise(commands))
    os.close(write_fd)  # unplugged
    deadline = time.monotonic() + 5.0
    while source._connected and time.monotonic() < deadline:
      time.sleep(0.005)
    gone = source.command(3.1)
    assert gone.hold and "disconnected" in gone.status and gone.loco[0] == 0.0
  finally:
    source.close()


def test_a_missing_device_is_named(config, tmp_path) -> None:
  with pytest.raises(FileNotFoundError, match="js7"):
    GamepadSource(config, tmp_path / "js7")


def test_the_d_pad_turns_the_neck_within_its_range(config) -> None:
  assert any("yaw" in n for n in config.head_joints)
  read_fd, write_fd = os.pipe()
  source = GamepadSource(config, os.fdopen(read_fd, "rb", buffering=0))
  try:
    os.write(write_fd, event(JS_BUTTON, PAD.deadman[0], 1) + event(JS_AXIS, PAD.dpad_x, -32767))
    wait_until_read(source, PAD.dpad_x)
    heads = [source.command(0.02 * k).head for k in range(400)]  # 8 s of D-pad left
    yaw = config.head_joints.index(next(n for n in config.head_joints if "yaw" in n))
    assert heads[50][yaw] > 0.0  # left = +yaw
    assert heads[-1][yaw] == pytest.approx(config.head_limits[yaw, 1], abs=1e-6)
  finally:
    os.close(write_fd)
    source.close()
