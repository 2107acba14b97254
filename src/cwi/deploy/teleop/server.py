"""The teleop server: serves the WebXR page and takes the headset's stream over a WebSocket.

One port serves both: plain HTTP GETs of the page (`/`, `/teleop.js`; `/?test=1` is the scripted
test input) and the WebSocket at `/ws`. The asyncio loop runs in a background thread, so a
synchronous control loop polls `command(t)` (a `CommandSource`) at its own rate; all state the
two share is behind one lock.

Safety: every frame is validated (`messages.parse_message`); a rejected one is counted and
answered with an error frame, never raised. The command holds (zero velocity, height, head and
hands where they are; `hold=True`) while no client is connected, before calibration, when no
valid xr frame came for `hold_timeout_s`, and while the dead-man (squeeze) is released. Only
one client controls at a time.

The watchdog times a frame by the client's own send time (its `t`, the page's monotonic clock,
put on our clock by `ClientClock`), not by when the server got to it: a frame that waited in a
backlog (a flood, a stalled network) is as old as it is, one older than `hold_timeout_s` is
dropped as stale (counted), so the hold engages `hold_timeout_s` after the client's last send
whatever the backlog.

Off loopback: a token is required, and TLS (`certfile`/`keyfile`) unless `insecure_no_tls`
says, loudly, that the token and the stream may cross the network in clear. Everything served
needs the token then: the page's first load carries it in its URL (`/?token=...`) and gets a
cookie (a value derived from the token, HttpOnly, SameSite=Strict) that authenticates its script,
its reloads and its WebSocket; scripts may pass `?token=` to `/ws` instead. The URL the server
prints masks the token.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import ipaddress
import json
import logging
import math
import socket
import ssl
import threading
import time
import warnings
from collections.abc import Callable
from http.cookies import CookieError, SimpleCookie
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
  decode_message,
  frame_time,
  validate_message,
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
PAGE_COOKIE = "cwi_teleop"
"""The cookie that authenticates the page after its first load with `?token=`."""
MASKED_TOKEN = "********"
CLOCK_DRIFT = 1e-3
"""How fast (s/s) the client clock's offset estimate may rise: real clocks drift by ~1e-5 s/s;
a backlog that builds faster than this cannot pass its frames off as fresh."""


def is_loopback(host: str) -> bool:
  if host == "localhost":
    return True
  try:
    return ipaddress.ip_address(host).is_loopback
  except ValueError:
    return False


class ClientClock:
  """A client's send times on our clock, from its messages' own `t` (one per connection).

  offset = min over frames of (receipt - t): our clock minus the client's, plus the least
  delay seen, so `t + offset` is never before the true send (a frame looks at most that least
  delay younger than it is, well under a millisecond on a LAN). The minimum may rise by
  CLOCK_DRIFT per second, so a client clock a little slower than ours does not make fresh
  frames look old over a long session. A `t` that goes back (the client's clock restarted)
  starts the estimate again: a backlog keeps its frames' order, so it never does that."""

  def __init__(self) -> None:
    self.offset = math.nan
    self.last_t = -math.inf
    self.last_receipt = math.nan

  def sent_at(self, t: float, receipt: float) -> float:
    if math.isnan(self.offset) or t < self.last_t:
      self.offset = receipt - t
    else:
      drift = CLOCK_DRIFT * (receipt - self.last_receipt)
      self.offset = min(self.offset + drift, receipt - t)
    self.last_t, self.last_receipt = t, receipt
    return t + self.offset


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
    insecure_no_tls: bool = False,
    clock: Callable[[], float] = time.monotonic,
  ) -> None:
    loopback = is_loopback(host)
    if not token and not loopback:
      raise ValueError(
        f"binding the teleop server to {host!r} (not loopback) needs --token: anyone on the "
        "network could drive the robot otherwise"
      )
    if (certfile is None) != (keyfile is None):
      raise ValueError("TLS needs both --certfile and --keyfile")
    if certfile is None and not loopback and not insecure_no_tls:
      raise ValueError(
        f"binding the teleop server to {host!r} (not loopback) needs TLS: --certfile CERT.pem "
        "--keyfile KEY.pem (the token and the operator's stream would cross the network in "
        "clear otherwise); --insecure-no-tls accepts that risk"
      )
    self.config = config
    self.host = host
    self.token = token or None
    self._ssl: ssl.SSLContext | None = None
    if certfile is not None:
      self._ssl = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
      # No TLS 1.3 session tickets: sent right after the handshake, they race a threaded
      # client's first write (websockets' sync client reads in one thread, writes the upgrade in
      # another) and can hang its handshake; one long-lived client gains nothing from resuming.
      self._ssl.num_tickets = 0
      try:
        self._ssl.load_cert_chain(certfile, keyfile)
      except (OSError, ssl.SSLError) as error:
        raise ValueError(
          f"--certfile {certfile} / --keyfile {keyfile}: expected a PEM certificate and its "
          f"private key ({type(error).__name__}: {error})"
        ) from error
    self.warning = ""
    """Said where the operator looks (`cwi teleop`, `cwi sim2sim` print it); '' when safe."""
    if self._ssl is None and not loopback:
      self.warning = (
        f"WARNING: --insecure-no-tls: serving plain http on {host}; the token and every frame "
        "cross the network in clear (anyone on it can read the token and drive the robot)"
      )
      warnings.warn(self.warning, UserWarning, stacklevel=2)
    # What the page's cookie holds: derived from the token, so the browser never stores it.
    self._page_key = (
      hmac.new(self.token.encode(), b"cwi-teleop-page", hashlib.sha256).hexdigest()
      if self.token
      else ""
    )
    self._clock = clock
    self._lock = threading.Lock()
    self._shaper = CommandShaper(config)
    self._calibration: Calibration | None = None
    self._targets: Targets | None = None
    self._client_clock = ClientClock()
    self._last_sent = -math.inf
    """The last fresh frame's send time (our clock): what the watchdog times."""
    self._last_received = -math.inf
    self._last_lag = 0.0
    """Receipt minus send time of the last frame (s): its age when it came."""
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
      "stale": 0,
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
    """The page's URL to print: the token masked (the operator has it; logs need not)."""
    return self.page_url(reveal_token=False)

  def page_url(self, reveal_token: bool = False) -> str:
    scheme = "https" if self._ssl else "http"
    if is_loopback(self.host):
      host = "localhost"
    elif self.host in ("", "0.0.0.0", "::"):
      host = socket.gethostname()  # every interface: this machine's name is the best guess
    else:
      host = self.host
    query = ""
    if self.token:
      query = f"?token={self.token if reveal_token else MASKED_TOKEN}"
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
    now, timeout = self._clock(), self.config.hold_timeout_s
    age = now - self._last_sent
    if age > timeout:
      if not math.isfinite(age):
        return "no input yet"
      # The age is the last frame's lag plus the time since it arrived: 'late' when the lag is
      # the larger part (a backlog), 'no input' when the client went quiet.
      if self._last_lag > now - self._last_received:
        return f"input {self._last_lag * 1e3:.0f} ms late (stale frames dropped)"
      return f"no input for {age * 1e3:.0f} ms"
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
    name = STATIC_FILES.get(url.path)
    if url.path != WEBSOCKET_PATH and name is None:
      return connection.respond(404, "not found\n")
    by_query = self._query_token_ok(url.query)
    if self.token is not None and not (by_query or self._cookie_ok(request)):
      with self._lock:
        self.counters["refused"] += 1
      return connection.respond(
        403, "missing or wrong token: open the page with ?token=<the --token cwi was given>\n"
      )
    if name is None:  # The WebSocket path (every other path without a file got its 404).
      return None
    path = STATIC_DIR / name
    response = connection.respond(200, path.read_text(encoding="utf-8"))
    del response.headers["Content-Type"]
    response.headers["Content-Type"] = CONTENT_TYPES[path.suffix]
    response.headers["Cache-Control"] = "no-store"
    # The URL may hold the token: no Referer carries it anywhere.
    response.headers["Referrer-Policy"] = "no-referrer"
    if by_query:
      secure = "; Secure" if self._ssl is not None else ""
      response.headers["Set-Cookie"] = (
        f"{PAGE_COOKIE}={self._page_key}; Path=/; HttpOnly; SameSite=Strict{secure}"
      )
    return response

  def _query_token_ok(self, query: str) -> bool:
    if self.token is None:
      return False
    given = parse_qs(query).get("token", [""])[0]
    return hmac.compare_digest(given.encode(), self.token.encode())

  def _cookie_ok(self, request: Request) -> bool:
    cookies: SimpleCookie = SimpleCookie()
    for header in request.headers.get_all("Cookie"):
      with contextlib.suppress(CookieError):  # a malformed header is no cookie of ours
        cookies.load(header)
    given = cookies[PAGE_COOKIE].value if PAGE_COOKIE in cookies else ""
    return bool(self._page_key) and hmac.compare_digest(given.encode(), self._page_key.encode())

  async def _handle(self, ws: ServerConnection) -> None:
    with self._lock:
      busy = self._client is not None
      if not busy:
        self._client = ws
        self._client_clock = ClientClock()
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
        self._last_sent = self._last_received = -math.inf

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
    receipt = self._clock()
    try:
      data = decode_message(raw)
      t = frame_time(data)
      sent = math.nan
      if t is not None:
        with self._lock:
          sent = self._client_clock.sent_at(t, receipt)
          self._last_received, self._last_lag = receipt, receipt - sent
          if receipt - sent > self.config.hold_timeout_s:
            # Older than the watchdog allows: dropped before the (costly) validation, so a
            # backlog drains fast; it must not move the robot, nor use up a pending
            # calibration request (the operator's pose then is not the pose now).
            self.counters["stale"] += 1
            return None
      message = validate_message(data)
    except MessageError as error:
      return self._reject(error.field, error.expected)
    except Exception as error:  # a validator bug must not kill it
      return self._reject("", f"unexpected {type(error).__name__}")
    with self._lock:
      self.counters["received"] += 1
      if isinstance(message, Calibrate):
        self._calibrate_requested = True
        return None
      return self._on_xr(message, sent)

  def _on_xr(self, frame: XrFrame, sent: float) -> str | None:
    """A valid, fresh xr frame sent at `sent` (our clock; lock held): refresh the watchdog,
    calibrate if asked, map."""
    self._last_sent = sent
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
