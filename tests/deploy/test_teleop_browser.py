"""The whole path without a headset: headless Chromium loads the page in test-input mode
(`/?test=1`), which streams the scripted trajectory over the WebSocket; the commands a 50 Hz
polling loop gets from `command(t)` follow it (the v_x ramp, the hand sinusoids scaled to the
robot, the head turn) and hold while the script releases the dead-man; the page itself shows the
state (read from its DOM over Chromium's DevTools protocol): following, then holding."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from cwi.deploy.teleop.mapping import SHOULDER_PER_EYE_HEIGHT, TeleopConfig, apply_deadzone
from cwi.deploy.teleop.server import TeleopServer
from cwi.deploy.teleop.testing import (
  TEST_AMPLITUDE,
  TEST_EYE_HEIGHT,
  TEST_HAND_HEIGHT,
  TEST_HEAD_PERIOD_S,
  TEST_HEAD_YAW,
  TEST_PERIOD_S,
  TEST_RAMP_S,
  TEST_RELEASE_S,
  TEST_START_S,
  synthetic_metadata,
)

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = (
  "--headless",
  "--no-sandbox",
  "--disable-gpu",
  "--disable-quic",
  "--no-first-run",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
  "--remote-debugging-port=0",  # the port goes to <profile>/DevToolsActivePort
)
START_TIMEOUT_S = 40.0
"""Chromium's start on a loaded machine, plus the script's 6 s."""

pytestmark = pytest.mark.skipif(
  not CHROMIUM.exists(), reason=f"headless browser test needs Chromium at {CHROMIUM}"
)


@contextmanager
def chromium(url: str, profile: Path, *flags: str) -> Iterator[subprocess.Popen]:
  process = subprocess.Popen(
    [str(CHROMIUM), *FLAGS, *flags, f"--user-data-dir={profile}", url],
    stdout=subprocess.DEVNULL,
    stderr=subprocess.DEVNULL,
    start_new_session=True,  # its own process group: stopped with all its helpers below
  )
  try:
    yield process
  finally:
    os.killpg(process.pid, signal.SIGTERM)
    try:
      process.wait(timeout=10)
    except subprocess.TimeoutExpired:
      os.killpg(process.pid, signal.SIGKILL)
      process.wait(timeout=10)


def page_state(profile: Path) -> str:
  """The class of the page's state banner (active / hold / off), read over DevTools."""
  return evaluate(profile, "document.getElementById('state').className")


def evaluate(profile: Path, expression: str):
  """The value of a JavaScript expression in the page, over DevTools."""
  from websockets.sync.client import connect

  port = int((profile / "DevToolsActivePort").read_text().split()[0])
  with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=5) as reply:
    page = next(t for t in json.load(reply) if t["type"] == "page")
  request = {
    "id": 1,
    "method": "Runtime.evaluate",
    "params": {"expression": expression, "returnByValue": True},
  }
  with connect(page["webSocketDebuggerUrl"], open_timeout=5) as devtools:
    devtools.send(json.dumps(request))
    while True:
      message = json.loads(devtools.recv(timeout=5))
      if message.get("id") == 1:
        return message["result"]["result"]["value"]


def test_page_test_input_drives_the_polled_commands(tmp_path):
  config = TeleopConfig.from_metadata(synthetic_metadata())
  samples = []  # (script time after the still start u, command)
  shown = {}  # what the page's banner showed: while following, and while the dead-man is off
  profile = tmp_path / "profile"
  with (
    TeleopServer(config, port=0) as server,
    chromium(f"http://127.0.0.1:{server.port}/?test=1", profile),
  ):
    start = time.monotonic()
    while time.monotonic() - start < START_TIMEOUT_S:
      command = server.command(time.monotonic() - start)
      t_client = command.extra["t_client"]
      if math.isfinite(t_client):
        u = t_client - TEST_START_S
        samples.append((u, command))
        if u > 2.0 and "following" not in shown:
          shown["following"] = page_state(profile)
        if u > TEST_RELEASE_S[0] + 0.2 and "released" not in shown:
          shown["released"] = page_state(profile)
        if u > TEST_RELEASE_S[1] - 0.05:
          break
      time.sleep(0.02)
    counters = dict(server.counters)
  assert samples, f"the page streamed nothing in {START_TIMEOUT_S} s (counters {counters})"
  assert samples[-1][0] > TEST_RELEASE_S[1] - 0.05, f"stream stopped early ({counters})"
  assert counters["rejected"] == 0 and counters["calibrations"] == 1

  scale = config.arm_length / (TEST_EYE_HEIGHT * SHOULDER_PER_EYE_HEIGHT - TEST_HAND_HEIGHT)
  neutral = config.neutral_hand_keypoints.reshape(2, 3, 3)
  active = [(u, c) for u, c in samples if 1.0 <= u < TEST_RELEASE_S[0] - 0.1]
  assert len(active) > 100, len(active)  # about 50 Hz for 3.9 s
  left_z, right_x = [], []
  for u, command in active:
    assert not command.hold, (u, command.status)
    wave = scale * TEST_AMPLITUDE * math.sin(2 * math.pi * u / TEST_PERIOD_S)
    ramp = apply_deadzone(min(u / TEST_RAMP_S, 1.0), config.deadzone) * 1.0
    assert command.loco[0] == pytest.approx(ramp, abs=0.12), u
    np.testing.assert_allclose(command.loco[1:3], 0.0, atol=1e-9)
    hands = command.hand_keypoints.reshape(2, 3, 3) - neutral
    np.testing.assert_allclose(hands[0, :, 2], wave, atol=0.05, err_msg=f"left z at u={u:.2f}")
    np.testing.assert_allclose(hands[1, :, 0], wave, atol=0.05, err_msg=f"right x at u={u:.2f}")
    np.testing.assert_allclose(hands[0, :, :2], 0.0, atol=1e-6)
    np.testing.assert_allclose(hands[1, :, 1:], 0.0, atol=1e-6)
    yaw = TEST_HEAD_YAW * math.sin(2 * math.pi * u / TEST_HEAD_PERIOD_S)
    assert command.head[0] == pytest.approx(yaw, abs=0.06), u
    assert command.head[1] == pytest.approx(0.0, abs=1e-6)
    left_z.append(hands[0, 0, 2])
    right_x.append(hands[1, 0, 0])
  # The hands really moved (not just a held neutral within tolerance), and v_x ramped up.
  assert max(left_z) > 0.8 * scale * TEST_AMPLITUDE and min(left_z) < -0.8 * scale * TEST_AMPLITUDE
  assert max(right_x) > 0.8 * scale * TEST_AMPLITUDE
  vx = [c.loco[0] for _, c in active]
  assert vx[-1] > 0.9 and all(b >= a - 1e-9 for a, b in itertools.pairwise(vx))
  released = [c for u, c in samples if TEST_RELEASE_S[0] + 0.1 <= u < TEST_RELEASE_S[1] - 0.05]
  assert released and all(c.hold and "dead-man" in c.status for c in released)
  assert all(c.loco[0] == 0.0 for c in released)
  assert shown == {"following": "active", "released": "hold"}


def test_the_page_works_with_the_token_over_https(tmp_path):
  """Off loopback the server needs the token for everything and TLS: the browser's first load
  carries `?token=`, the cookie it gets authenticates the script and the WebSocket (whose URL no
  longer has the token), and the page takes the token out of its address bar. (Served here on
  loopback with TLS and a token, which is what a network bind requires.)"""
  from tests.deploy.test_teleop_security import TOKEN, make_cert

  cert, key = make_cert(tmp_path)
  config = TeleopConfig.from_metadata(synthetic_metadata())
  profile = tmp_path / "profile"
  with TeleopServer(config, port=0, token=TOKEN, certfile=str(cert), keyfile=str(key)) as server:
    url = f"https://127.0.0.1:{server.port}/?token={TOKEN}&test=1"
    with chromium(url, profile, "--ignore-certificate-errors"):
      start = time.monotonic()
      while time.monotonic() - start < START_TIMEOUT_S:
        server.command(time.monotonic() - start)
        if server.counters["calibrations"] == 1 and server.counters["received"] > 20:
          break
        time.sleep(0.02)
      counters = dict(server.counters)
      location = evaluate(profile, "location.href")
      state = page_state(profile)
  assert counters["calibrations"] == 1 and counters["received"] > 20, counters
  assert counters["refused"] == 0, counters  # the script and the WebSocket: by the cookie
  assert TOKEN not in location and location.endswith("/?test=1"), location
  assert state in ("active", "hold"), state  # connected (status frames arrive)
