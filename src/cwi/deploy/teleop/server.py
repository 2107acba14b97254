"""The teleop server: serves the WebXR page and takes the headset's stream over a WebSocket.

One port serves both: plain HTTP GETs of the page (`/`, `/teleop.js`; `/?test=1` is the scripted
test input) and the WebSocket at `/ws`. The asyncio loop runs in a background thread, so a
synchronous control loop polls `command(t)` (a `CommandSource`) at its own rate; all state the
two share is behind one lock.

Safety: every frame is validated (`messages.parse_message`); a rejected one is counted and
answered with an error frame, never raised. The command holds (zero velocity, height, head and
hands where they are; `hold=True`) while no client is connected, before calibration, when no
valid xr frame came for `hold_timeout_s`, and while the dead-man (squeeze) is released. Only
one client controls at a time. Binding to anything but loopback needs a token, which the page
passes on in the WebSocket URL (`/ws?token=...`, from its own URL's `token` query).
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
import logging
import math
import ssl
import threading
import time
from collections.abc import Callable
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import numpy as np
from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from cwi.deploy.commands import DeployCommand
from cwi.deploy.teleop.mapping import (
  Calibration,
  CalibrationError,
  CommandShaper,
  Targets,
  TeleopConfig,
  calibrate,
  calibration_gesture,
  map_frame,
)
from cwi.deploy.teleop.messages import (
  PROTOCOL_VERSION,
  Calibrate,
  MessageError,
  XrFrame,
  parse_message,
)

STATIC_DIR = Path(__file__).parent / "static"
STATIC_FILES = {"/": "index.html", "/index.html": "index.html", "/teleop.js": "teleop.js"}
CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8"}
WEBSOCKET_PATH = "/ws"
MAX_FRAME_BYTES = 1 << 20
"""Frames above this close the connection (websockets' limit); below it, `MAX_MESSAGE_BYTES`
rejects them one by one."""
STATUS_PERIOD_S = 0.1
OUTBOX_SIZE = 64
"""Replies (status, errors) queued per client; beyond, they are dropped."""


def is_loopback(host: str) -> bool:
  if host == "localhost":
    return True
  try:
    return ipaddress.ip_address(host).is_loopback
  except ValueError:
    return False


class TeleopServer:
  """The headset as a `CommandSource`. Starts serving on construction; `close()` stops it."""

  def __init__(
    self,
    config: TeleopConfig,
    host: str = "127.0.0.1",
    port: int = 8765,
    token: str | None = None,
    certfile: str | None = None,
    keyfile: str | None = None,
    clock: Callable[[], float] = time.monotonic,
  ) -> None:
    if not token and not is_loopback(host):
      raise ValueError(
        f"binding the teleop server to {host!r} (not loopback) needs --token: anyone on the "
        "network could drive the robot otherwise"
      )
    if (certfile is None) != (keyfile is None):
      raise ValueError("TLS needs both --certfile and --keyfile")
    self.config = config
    self.host = host
    self.token = token or None
    self._ssl: ssl.SSLContext | None = None
    if certfile is not None:
      self._ssl = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
      self._ssl.load_cert_chain(certfile, keyfile)
    self._clock = clock
    self._lock = threading.Lock()
    self._shaper = CommandShaper(config)
    self._calibration: Calibration | None = None
    self._targets: Targets | None = None
    self._last_valid = -math.inf
    self._last_frame_t = math.nan
    self._calibrate_requested = False
    self._gesture_held = False
    self._client: ServerConnection | None = None
    self._last_poll: float | None = None
    self._last_command: DeployCommand | None = None
    self.counters = {
      "received": 0,
      "rejected": 0,
      "refused": 0,
      "calibrations": 0,
      "dropped_replies": 0,
    }
    self.last_error = ""
    self._port = port
    self._ready = threading.Event()
    self._startup_error: BaseException | None = None
    self._loop: asyncio.AbstractEventLoop | None = None
    self._stop: asyncio.Event | None = None
    self._thread = threading.Thread(target=self._run, name="cwi-teleop", daemon=True)
    self._thread.start()
    self._ready.wait(timeout=10.0)
    if self._startup_error is not None:
      error = self._startup_error
      raise RuntimeError(f"teleop server could not start on {host}:{port}: {error}") from error
    if not self._ready.is_set():
      raise RuntimeError(f"teleop server did not start on {host}:{port} within 10 s")

  # The CommandSource side (the control loop's thread).

  @property
  def port(self) -> int:
    return self._port

  @property
  def url(self) -> str:
    scheme = "https" if self._ssl else "http"
    host = "localhost" if is_loopback(self.host) else self.host
    query = f"?token={self.token}" if self.token else ""
    return f"{scheme}://{host}:{self._port}/{query}"

  @property
  def ws_url(self) -> str:
    """The WebSocket URL for a client on this machine (tests, scripts)."""
    scheme = "wss" if self._ssl else "ws"
    query = f"?token={self.token}" if self.token else ""
    host = "[::1]" if ":" in self.host else "127.0.0.1"
    return f"{scheme}://{host}:{self._port}{WEBSOCKET_PATH}{query}"

  def command(self, t: float) -> DeployCommand:
    with self._lock:
      dt = 0.0 if self._last_poll is None else t - self._last_poll
      self._last_poll = t
      reason = self._hold_reason()
      loco, head, hands = self._shaper.step(dt, None if reason else self._targets)
      command = DeployCommand(
        loco=loco,
        head=head,
        hand_keypoints=hands,
        hold=bool(reason),
        status=f"hold: {reason}" if reason else "teleop",
        extra={
          "t_client": self._last_frame_t,
          "calibrated": self._calibration is not None,
          **self.counters,
        },
      )
      self._last_command = command
      return command

  def close(self) -> None:
    if self._loop is not None and self._stop is not None and self._thread.is_alive():
      self._loop.call_soon_threadsafe(self._stop.set)
    self._thread.join(timeout=5.0)

  def __enter__(self) -> TeleopServer:
    return self

  def __exit__(self, *_: object) -> None:
    self.close()

  def _hold_reason(self) -> str:
    """Why the command holds now ('' when it does not); call with the lock held."""
    if self._client is None:
      return "no client connected"
    if self._calibration is None:
      return "not calibrated (arms hanging, look ahead, press both thumbsticks)"
    age = self._clock() - self._last_valid
    if age > self.config.hold_timeout_s:
      return f"no input for {age * 1e3:.0f} ms" if math.isfinite(age) else "no input yet"
    if self._targets is None or not self._targets.deadman:
      return "dead-man released (squeeze a grip)"
    return ""

  # The network side (the server's thread).

  def _run(self) -> None:
    self._loop = asyncio.new_event_loop()
    try:
      self._loop.run_until_complete(self._main())
    except BaseException as error:  # reported to the constructor
      self._startup_error = error
      self._ready.set()
    finally:
      self._loop.close()

  async def _main(self) -> None:
    self._stop = asyncio.Event()
    # Browsers open and drop speculative connections; websockets logs each as a failed
    # handshake. The handler catches everything of ours, so nothing below CRITICAL matters.
    quiet = logging.getLogger("cwi.teleop.websockets")
    quiet.setLevel(logging.CRITICAL)
    async with serve(
      self._handle,
      self.host,
      self._port,
      process_request=self._process_request,
      max_size=MAX_FRAME_BYTES,
      compression=None,
      close_timeout=1.0,
      ssl=self._ssl,
      logger=quiet,
    ) as server:
      self._port = next(iter(server.sockets)).getsockname()[1]
      self._ready.set()
      await self._stop.wait()

  def _process_request(self, connection: ServerConnection, request: Request) -> Response | None:
    url = urlsplit(request.path)
    if url.path == WEBSOCKET_PATH:
      if self.token is not None:
        given = parse_qs(url.query).get("token", [""])[0]
        if not hmac.compare_digest(given.encode(), self.token.encode()):
          with self._lock:
            self.counters["refused"] += 1
          return connection.respond(403, "missing or wrong token\n")
      return None
    name = STATIC_FILES.get(url.path)
    if name is None:
      return connection.respond(404, "not found\n")
    path = STATIC_DIR / name
    response = connection.respond(200, path.read_text(encoding="utf-8"))
    del response.headers["Content-Type"]
    response.headers["Content-Type"] = CONTENT_TYPES[path.suffix]
    response.headers["Cache-Control"] = "no-store"
    return response

  async def _handle(self, ws: ServerConnection) -> None:
    with self._lock:
      busy = self._client is not None
      if not busy:
        self._client = ws
    if busy:
      with contextlib.suppress(ConnectionClosed):
        await ws.send(_error_frame("", "another client is already connected"))
        await ws.close(1013, "another client is connected")
      return
    # Replies go through a bounded queue and their own task: a client that does not read can
    # fill it (replies are then dropped and counted) but never stall the receive loop.
    outbox: asyncio.Queue[str] = asyncio.Queue(maxsize=OUTBOX_SIZE)
    tasks = [
      asyncio.create_task(self._send_status(outbox)),
      asyncio.create_task(self._send_replies(ws, outbox)),
    ]
    try:
      async for raw in ws:
        reply = self._on_frame(raw)
        if reply is not None:
          self._post(outbox, reply)
    except ConnectionClosed as closed:  # a normal end, or a frame over MAX_FRAME_BYTES
      codes = {c.code for c in (closed.rcvd, closed.sent) if c is not None}
      if 1009 in codes:
        with self._lock:
          self.counters["rejected"] += 1
          self.last_error = f"frame over {MAX_FRAME_BYTES} bytes"
    finally:
      for task in tasks:
        task.cancel()
      with self._lock:
        self._client = None
        self._last_valid = -math.inf

  def _post(self, outbox: asyncio.Queue[str], frame: str) -> None:
    try:
      outbox.put_nowait(frame)
    except asyncio.QueueFull:
      with self._lock:
        self.counters["dropped_replies"] += 1

  async def _send_replies(self, ws: ServerConnection, outbox: asyncio.Queue[str]) -> None:
    with contextlib.suppress(ConnectionClosed, asyncio.CancelledError):
      while True:
        await ws.send(await outbox.get())

  def _on_frame(self, raw: str | bytes) -> str | None:
    """Handle one frame; returns the error frame to send back, if any. Never raises."""
    try:
      message = parse_message(raw)
    except MessageError as error:
      return self._reject(error.field, error.expected)
    except Exception as error:  # a validator bug must not kill it
      return self._reject("", f"unexpected {type(error).__name__}")
    with self._lock:
      if isinstance(message, Calibrate):
        self.counters["received"] += 1
        self._calibrate_requested = True
        return None
      return self._on_xr(message)

  def _on_xr(self, frame: XrFrame) -> str | None:
    """A valid xr frame (lock held): refresh the watchdog, calibrate if asked, map."""
    self.counters["received"] += 1
    self._last_valid = self._clock()
    self._last_frame_t = frame.t
    gesture = calibration_gesture(frame)
    reply = None
    if self._calibrate_requested or (gesture and not self._gesture_held):
      self._calibrate_requested = False
      try:
        self._calibration = calibrate(frame, self.config)
        self.counters["calibrations"] += 1
      except CalibrationError as error:
        self.last_error = str(error)
        reply = _error_frame("calibrate", str(error))
    self._gesture_held = gesture
    if self._calibration is not None:
      try:
        previous = self._targets.hands if self._targets is not None else self._shaper.hands
        self._targets = map_frame(frame, self._calibration, self.config, previous)
      except Exception as error:  # hold and report, never crash
        self._targets = None
        self.last_error = f"mapping failed: {type(error).__name__}: {error}"
        reply = _error_frame("", self.last_error)
    return reply

  def _reject(self, field: str, expected: str) -> str:
    with self._lock:
      self.counters["rejected"] += 1
      self.last_error = f"{field or 'message'}: {expected}"
    return _error_frame(field, expected)

  async def _send_status(self, outbox: asyncio.Queue[str]) -> None:
    """Status frames to the page (its hold display), every STATUS_PERIOD_S."""
    with contextlib.suppress(asyncio.CancelledError):
      while True:
        with self._lock:
          reason = self._hold_reason()
          last = self._last_command
          frame = {
            "v": PROTOCOL_VERSION,
            "type": "status",
            "hold": bool(reason),
            "status": f"hold: {reason}" if reason else "teleop",
            "calibrated": self._calibration is not None,
            "error": self.last_error,
            **self.counters,
          }
          if last is not None:
            frame["loco"] = np.round(last.loco, 4).tolist()
            frame["head"] = np.round(last.head, 4).tolist()
        self._post(outbox, json.dumps(frame))
        await asyncio.sleep(STATUS_PERIOD_S)


def _error_frame(field: str, error: str) -> str:
  return json.dumps({"v": PROTOCOL_VERSION, "type": "error", "field": field, "error": error})
