"""The teleop server as the control loop sees it: the watchdog and the dead-man hold (under a
flood too), the token for non-loopback binds, one controlling client, the page over HTTP, and
fuzzed frames that are counted as rejected without ever hurting the server. TLS, the page's
token and the masked URL: test_teleop_security.py."""

from __future__ import annotations

import contextlib
import json
import math
import select
import subprocess
import sys
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from cwi.deploy.teleop import TeleopOptions, load_config, open_source, run_teleop
from cwi.deploy.teleop.mapping import TeleopConfig
from cwi.deploy.teleop.messages import MessageError, parse_message
from cwi.deploy.teleop.server import CLOCK_DRIFT, MAX_FRAME_BYTES, ClientClock, TeleopServer
from cwi.deploy.teleop.testing import scripted_message, synthetic_metadata

CALIBRATE = json.dumps({"v": 1, "type": "calibrate"})
TOLERANCE_S = 0.15
"""Scheduling slack on a loaded 2-core machine, on top of the 200 ms timeout."""


@pytest.fixture(scope="module")
def config() -> TeleopConfig:
  return TeleopConfig.from_metadata(synthetic_metadata())


def wait_for(predicate, timeout: float = 3.0) -> None:
  deadline = time.monotonic() + timeout
  while not predicate():
    if time.monotonic() > deadline:
      raise AssertionError("condition not met in time")
    time.sleep(0.005)


def stream(ws, server: TeleopServer, start_s: float, frames: int, grip: float = 1.0) -> float:
  """`frames` scripted xr frames at 50 Hz, polling the server like a control loop; returns the
  last one's `t`. A frame's `t` is its send time on the client's clock (time.monotonic(), as
  the page's is performance.now()): the watchdog times frames by it."""
  sent = math.nan
  for i in range(frames):
    message = scripted_message(start_s + 0.02 * i)
    for side in ("left", "right"):
      message[side]["buttons"][1] = grip
    message["t"] = sent = time.monotonic()
    ws.send(json.dumps(message))
    server.command(start_s + 0.02 * i)
    time.sleep(0.02)
  return sent


def test_watchdog_holds_within_200_ms_and_on_disconnect(config):
  with TeleopServer(config, port=0) as server:
    assert server.command(0.0).hold and "no client" in server.command(0.0).status
    with connect(server.ws_url) as ws:
      ws.send(CALIBRATE)
      last_sent = stream(ws, server, 1.2, 25)
      wait_for(lambda: server.counters["received"] == 26)
      before = server.command(2.0)
      assert not before.hold and before.status == "teleop" and before.extra["calibrated"]
      assert before.loco[0] > 0.0
      t = 2.0
      while not (held := server.command(t)).hold:
        t += 0.005
        time.sleep(0.005)
      # From the client's send of the last frame (its `t`, read just before the send): never
      # early, and late by at most this machine's scheduling slack.
      elapsed = time.monotonic() - last_sent
      assert 0.2 <= elapsed <= 0.2 + TOLERANCE_S, elapsed
      assert "no input for" in held.status
      np.testing.assert_allclose(held.loco, [0.0, 0.0, 0.0, before.loco[3]])
      np.testing.assert_allclose(held.hand_keypoints, before.hand_keypoints, atol=0.02)
      # Fresh input releases the hold; closing the connection holds again.
      stream(ws, server, 2.0, 5)
      assert not server.command(2.2).hold
    closed = time.monotonic()
    wait_for(lambda: server.command(2.3).hold, timeout=0.2 + TOLERANCE_S)
    assert time.monotonic() - closed <= 0.2 + TOLERANCE_S
    assert "no client" in server.command(2.4).status


def test_deadman_released_holds_and_status_frames_say_so(config):
  with TeleopServer(config, port=0) as server, connect(server.ws_url) as ws:
    ws.send(CALIBRATE)
    stream(ws, server, 1.0, 10, grip=0.0)
    command = server.command(1.3)
    assert command.hold and "dead-man" in command.status
    status = None
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
      frame = json.loads(ws.recv(timeout=1.0))
      if frame["type"] == "status" and frame["received"] >= 11:
        status = frame
        break
    assert status is not None and status["hold"] and "dead-man" in status["status"]
    stream(ws, server, 1.2, 10, grip=1.0)
    assert not server.command(1.5).hold


def test_non_loopback_bind_needs_a_token(config):
  with pytest.raises(ValueError, match="needs --token"):
    TeleopServer(config, host="0.0.0.0", port=0)
  with pytest.raises(ValueError, match="needs --token"):
    TeleopServer(config, host="robot.local", port=0, token="")
  with (
    pytest.warns(UserWarning, match="in clear"),
    TeleopServer(config, host="0.0.0.0", port=0, token="s3cret", insecure_no_tls=True) as server,
  ):
    assert "s3cret" not in server.url
    base = f"ws://127.0.0.1:{server.port}/ws"
    for url in (base, base + "?token=wrong", base + "?token="):
      with pytest.raises(InvalidStatus) as error, connect(url):
        pass
      assert error.value.response.status_code == 403
    assert server.counters["refused"] == 3
    with connect(base + "?token=s3cret") as ws:
      ws.send(json.dumps(scripted_message(0.0)))
      wait_for(lambda: server.counters["received"] == 1)


def test_one_client_controls_and_the_page_is_served(config):
  with TeleopServer(config, port=0) as server, connect(server.ws_url) as first:
    with connect(server.ws_url) as second:
      error = json.loads(second.recv(timeout=2.0))
      assert error["type"] == "error" and "already connected" in error["error"]
      with pytest.raises(ConnectionClosed):
        second.recv(timeout=2.0)
    first.send(json.dumps(scripted_message(0.0)))
    wait_for(lambda: server.counters["received"] == 1)
    page = urllib.request.urlopen(f"http://127.0.0.1:{server.port}/?test=1", timeout=5)
    assert page.headers["Content-Type"].startswith("text/html")
    assert b"teleop.js" in page.read()
    script = urllib.request.urlopen(f"http://127.0.0.1:{server.port}/teleop.js", timeout=5)
    assert script.headers["Content-Type"].startswith("text/javascript")
    assert b"immersive-vr" in script.read()
    with pytest.raises(urllib.error.HTTPError, match="404"):
      urllib.request.urlopen(f"http://127.0.0.1:{server.port}/../secrets", timeout=5)


def test_oversized_frame_closes_only_that_connection(config):
  with TeleopServer(config, port=0) as server:
    with connect(server.ws_url, max_size=None) as ws:
      ws.send("x" * (MAX_FRAME_BYTES + 1))
      with pytest.raises(ConnectionClosed):
        while True:
          ws.recv(timeout=2.0)
    wait_for(lambda: server.counters["rejected"] == 1)
    with connect(server.ws_url) as ws:
      ws.send(json.dumps(scripted_message(0.0)))
      wait_for(lambda: server.counters["received"] == 1)


# Fuzzing over a live connection: every frame is counted exactly once, as received if the
# validator accepts it and as rejected (with an error frame) otherwise, or as stale (an xr frame
# whose `t` says it is older than the watchdog allows is dropped before validation). The
# frames carry a fresh `t` (made when hypothesis draws the example) unless `t` is the mutation.

json_values = st.recursive(
  st.none()
  | st.booleans()
  | st.integers()
  | st.floats(allow_nan=True, allow_infinity=True)
  | st.text(max_size=10),
  lambda children: (
    st.lists(children, max_size=5)
    | st.dictionaries(
      st.sampled_from(["v", "type", "t", "head", "left", "pos", "quat"]) | st.text(max_size=5),
      children,
      max_size=5,
    )
  ),
  max_leaves=25,
)


def _fresh(**changes) -> str:
  return json.dumps({**scripted_message(1.0), "t": time.monotonic(), **changes}, allow_nan=True)


def _mutations():
  return st.builds(
    lambda key, value: _fresh(**{key: value}),
    st.sampled_from(sorted(scripted_message(1.0))),
    json_values,
  )


frames = (
  json_values.map(lambda v: json.dumps(v, allow_nan=True))
  | _mutations()
  | st.binary(max_size=256)
  | st.just("[" * 5000)
  | st.just(json.dumps({"v": 1, "type": "xr", "t": 0, "head": {"pos": list(range(100_000))}}))
  | st.builds(_fresh)
)


@pytest.fixture(scope="module")
def fuzz_target(config):
  with TeleopServer(config, port=0) as server, connect(server.ws_url) as ws:
    ws.send(CALIBRATE)
    # Counted before the first example takes its `before` snapshot (it arrives late under load).
    wait_for(lambda: server.counters["received"] == 1)
    yield server, ws


@settings(
  max_examples=150,
  deadline=None,
  suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(frame=frames)
def test_fuzzed_frames_are_counted_and_never_hurt_the_server(fuzz_target, frame):
  server, ws = fuzz_target
  before = dict(server.counters)
  try:
    parse_message(frame)
    valid = True
  except MessageError:
    valid = False
  ws.send(frame)
  keys = ("received", "rejected", "stale")

  def total(counters: dict) -> int:
    return sum(counters[key] for key in keys)

  wait_for(lambda: total(server.counters) == total(before) + 1)
  after = dict(server.counters)
  assert total(after) == total(before) + 1, (before, after)
  # A valid frame is never rejected, an invalid one never accepted.
  assert after["rejected" if valid else "received"] == before["rejected" if valid else "received"]
  # Each rejected frame is answered by an error frame (status frames come in between).
  kinds = []
  while after["rejected"] > before["rejected"] and "error" not in kinds:
    kinds.append(json.loads(ws.recv(timeout=2.0))["type"])
  command = server.command(time.monotonic())
  assert np.all(np.isfinite(command.loco)) and np.all(np.isfinite(command.hand_keypoints))


def test_server_still_serves_after_the_fuzzing(fuzz_target):
  server, ws = fuzz_target
  assert server.counters["rejected"] > 0
  # A fuzzed frame may have used up the calibration request on an implausible pose (refused):
  # the operator calibrates again, as at the start.
  ws.send(CALIBRATE)
  stream(ws, server, 1.0, 5)
  assert not server.command(time.monotonic()).hold
  deadline = time.monotonic() + 0.5
  kinds = set()
  with contextlib.suppress(TimeoutError):
    while time.monotonic() < deadline:
      kinds.add(json.loads(ws.recv(timeout=0.2))["type"])
  assert kinds <= {"status", "error"} and "status" in kinds


def test_run_teleop_serves_from_an_export_and_prints_commands(tmp_path):
  policy = tmp_path / "export" / "policy.json"
  policy.parent.mkdir()
  policy.write_text(json.dumps(synthetic_metadata()))
  options = TeleopOptions(policy=str(policy.parent), port=0, duration_s=0.3, print_every_s=0.1)
  assert load_config(options).arm_length == 0.5
  lines: list[str] = []
  run_teleop(options, log=lines.append)
  assert lines[0].startswith("teleop page: http://localhost:") and "adb reverse" in lines[1]
  assert any("HOLD" in line and "no client connected" in line for line in lines[2:])
  with pytest.raises(FileNotFoundError, match=r"policy\.json"):
    load_config(TeleopOptions(policy=str(tmp_path / "missing")))
  with pytest.raises(ValueError, match="needs --token"):
    open_source(TeleopOptions(policy=str(policy), host="0.0.0.0"))


def test_a_client_that_never_reads_does_not_stall_the_server(config):
  with (
    TeleopServer(config, port=0) as server,
    connect(server.ws_url, max_queue=1, close_timeout=0.5) as ws,
  ):
    for _ in range(300):
      ws.send("not json")
    wait_for(lambda: server.counters["rejected"] == 300)
    ws.send(CALIBRATE)
    stream(ws, server, 1.0, 5)
    wait_for(lambda: server.counters["received"] == 6)
    # Whether replies had to be dropped depends on the socket buffers and the scheduling (a
    # loopback socket may hold all of them); that a full outbox drops and counts is tested below.
    assert not server.command(1.2).hold


def test_a_full_outbox_drops_the_reply_and_counts_it(config):
  import asyncio

  with TeleopServer(config, port=0) as server:
    outbox: asyncio.Queue[str] = asyncio.Queue(maxsize=1)
    server._post(outbox, "first")
    server._post(outbox, "second")  # full: dropped, never blocking
    assert outbox.qsize() == 1 and server.counters["dropped_replies"] == 1


def test_client_clock_puts_send_times_on_the_server_clock():
  clock = ClientClock()
  # The client's clock reads 1000 s less than ours; the network takes 2 ms, sometimes 5 ms.
  assert clock.sent_at(t=1.0, receipt=1001.002) == pytest.approx(1001.002)
  assert clock.sent_at(t=1.1, receipt=1001.105) == pytest.approx(1001.102, abs=2e-4)
  # A frame that waited 0.8 s in a backlog is dated to its send, not to its receipt.
  assert clock.sent_at(t=1.2, receipt=1002.0) == pytest.approx(1001.202, abs=1e-3)
  # A backlog that lasts cannot pass its frames off as fresh: the estimate rises by at most
  # CLOCK_DRIFT per second (11 s since the first frame here; 0.798 s late, beyond the 2 ms).
  for k in range(1, 11):
    sent = clock.sent_at(t=1.2 + k, receipt=1002.0 + k)
  assert 1002.0 + 10 - sent == pytest.approx(0.798 - 11 * CLOCK_DRIFT, abs=1e-4)
  # A client clock 1e-4 slower than ours over an hour: fresh frames still look fresh.
  slow = ClientClock()
  for k in range(3601):
    sent = slow.sent_at(t=k * (1 - 1e-4), receipt=100.0 + k + 0.002)
  assert 100.0 + 3600.002 - sent < 0.01
  # The client's clock restarts (a `t` going back): the estimate starts again.
  assert slow.sent_at(t=0.5, receipt=5000.0) == pytest.approx(5000.0)


# A flood: a client that sends far faster than the server can take frames builds a backlog
# (socket buffers, then the server's queue). The client runs in its own process, as a browser
# would (a thread here would share the server's interpreter lock), and imports nothing of cwi
# (a fast start). Its frames carry its own send time as `t` (time.monotonic(): one clock for
# all processes of this machine), as the page's carry performance.now().
FLOOD_CLIENT = r"""
import json, sys, time
from websockets.sync.client import connect

url, template, seconds = sys.argv[1], json.loads(sys.argv[2]), float(sys.argv[3])
with connect(url) as ws:
  ws.send(json.dumps({"v": 1, "type": "calibrate"}))
  start = sent = time.monotonic()
  count = 0
  while sent - start < seconds:
    template["t"] = time.monotonic()
    ws.send(json.dumps(template))
    sent = time.monotonic()
    count += 1
  print(json.dumps({"last_sent": sent, "count": count, "seconds": sent - start}), flush=True)
  time.sleep(10.0)  # connected but quiet: only the watchdog can hold
"""
FLOOD_S = 2.0
DRAIN_S = 2.0
"""How long after the flood the command is watched (the old server followed for 1.17 s)."""


def test_watchdog_holds_within_200_ms_of_the_last_send_after_a_flood(config):
  with TeleopServer(config, port=0) as server:
    client = subprocess.Popen(
      [sys.executable, "-c", FLOOD_CLIENT, server.ws_url, json.dumps(scripted_message(0.0)), "2"],
      stdout=subprocess.PIPE,
      text=True,
    )
    try:
      followed = False
      report = None
      polls = []  # (time.monotonic(), hold) after the flood
      deadline = time.monotonic() + 30.0
      while time.monotonic() < deadline:
        command = server.command(time.monotonic())
        now = time.monotonic()
        if report is None:
          followed = followed or not command.hold
          if client.poll() is not None:
            raise AssertionError(f"the flood client exited with {client.returncode}")
          # The client prints once, when it stops; a non-blocking check of its pipe.
          if select.select([client.stdout], [], [], 0)[0]:
            report = json.loads(client.stdout.readline())
        else:
          polls.append((now, command.hold))
          if now > report["last_sent"] + DRAIN_S:
            break
        time.sleep(0.005)
      assert report is not None, "the flood client never finished"
      rate = report["count"] / report["seconds"]
      late = [now - report["last_sent"] for now, hold in polls if not hold]
      # After the last send + 200 ms (+ the scheduling slack of this machine) never following.
      assert not late or max(late) <= 0.2 + TOLERANCE_S, (
        f"followed {max(late):.2f} s after the last send ({rate:.0f} msgs/s, {server.counters})"
      )
      assert followed, f"never followed the flood ({server.counters})"
      assert server.counters["stale"] > 0, f"no backlog built ({rate:.0f} msgs/s)"
      # Held by the watchdog (while the backlog drains, its frames are dropped as stale).
      status = server.command(time.monotonic()).status
      assert polls[-1][1] and ("no input for" in status or "stale" in status), status
    finally:
      client.kill()
      client.wait(timeout=5)


@pytest.mark.parametrize(
  ("since_received", "lag", "reason"),
  [
    (0.197, 0.004, "no input for 201 ms"),  # the client went quiet; its last frame was 4 ms late
    (0.010, 0.300, "input 300 ms late"),  # a backlog: frames keep coming, each far too old
  ],
)
def test_hold_reason_names_what_made_the_input_stale(config, since_received, lag, reason):
  """The hold's reason: 'late' when the frames' own lag made them stale, 'no input' when the
  client stopped sending (under load the CI saw 'input 4 ms late' for a client gone quiet)."""
  now = 100.0
  with TeleopServer(config, port=0, clock=lambda: now) as server, server._lock:
    server._client = object()  # type: ignore[assignment]
    server._calibration = object()  # type: ignore[assignment]
    server._last_received = now - since_received
    server._last_lag = lag
    server._last_sent = server._last_received - lag
    assert reason in server._hold_reason()
