"""`cwi teleop`: options, building the config from an export, and a headless polling loop."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from cwi.deploy.commands import CommandSource
from cwi.deploy.teleop.mapping import TeleopConfig


@dataclass
class TeleopOptions:
  policy: str | None = None
  """An export's policy.json (or its folder); the teleop reads the command ranges, hand frames,
  neck joints and geometry from it. Without it, the policy shipped for `robot`
  (`cwi.examples.shipped_policy`), else `robot`'s spec (needs MuJoCo)."""
  robot: str = "oli"
  source: Literal["xr", "keyboard", "gamepad"] = "xr"
  """xr: the WebXR page and headset; keyboard: keys on this terminal; gamepad: a pad on this
  machine (Linux joystick device, `--device`)."""
  device: str = "/dev/input/js0"
  """`--source gamepad`: the joystick device."""
  host: str = "127.0.0.1"
  """Bind address; anything but loopback needs --token and TLS (--certfile/--keyfile). From a
  Quest on USB: `adb reverse tcp:PORT tcp:PORT` and open http://localhost:PORT/ in its browser
  (WebXR needs https or localhost)."""
  port: int = 8765
  token: str | None = None
  """Shared secret, needed for the page and the WebSocket: open `/?token=...` once (the page
  then holds a cookie). Printed masked."""
  certfile: str | None = None
  """TLS certificate (PEM) to serve https/wss; required off loopback."""
  keyfile: str | None = None
  """The certificate's private key (PEM)."""
  insecure_no_tls: bool = False
  """Off loopback, serve plain http anyway: the token and the stream cross the network in
  clear. Only on a network you trust."""
  rate_hz: float = 50.0
  """Polling rate of the loop that prints the commands."""
  duration_s: float = 0.0
  """Stop after this long; 0: until Ctrl-C."""
  print_every_s: float = 0.5


def load_config(options: TeleopOptions) -> TeleopConfig:
  from cwi.examples import SHIPPED_POLICIES

  shipped = SHIPPED_POLICIES / options.robot / "policy.json"
  if options.policy or shipped.is_file():
    path = Path(options.policy or shipped)
    if path.is_dir():
      path = path / "policy.json"
    if not path.is_file():
      raise FileNotFoundError(f"--policy: {path} does not exist (an export's policy.json)")
    return TeleopConfig.from_metadata(json.loads(path.read_text()))
  from cwi.robots import get_robot

  return TeleopConfig.from_spec(get_robot(options.robot))


def open_source(options: TeleopOptions, config: TeleopConfig | None = None) -> CommandSource:
  """The command source the options ask for (sim2sim uses this for `--commands teleop`)."""
  config = config or load_config(options)
  if options.source == "keyboard":
    from cwi.deploy.teleop.keyboard import KeyboardSource

    return KeyboardSource(config)
  if options.source == "gamepad":
    from cwi.deploy.teleop.gamepad import GamepadSource

    return GamepadSource(config, options.device)
  from cwi.deploy.teleop.server import TeleopServer

  return TeleopServer(
    config,
    host=options.host,
    port=options.port,
    token=options.token,
    certfile=options.certfile,
    keyfile=options.keyfile,
    insecure_no_tls=options.insecure_no_tls,
  )


def run_teleop(options: TeleopOptions, log: Callable[[str], None] = print) -> None:
  """Serve (or read keys) and poll the source at `rate_hz`, printing the commands: to check the
  headset, the calibration and the mapping without a robot or simulator."""
  if options.rate_hz <= 0:
    raise ValueError("--rate-hz must be positive")
  source = open_source(options)
  url = getattr(source, "url", None)
  if url:
    if options.token:
      note = "(the token masked: put in the --token you gave; test input: add &test=1)"
    else:
      note = "(test input: append ?test=1)"
    log(f"teleop page: {url}   {note}")
    warning = getattr(source, "warning", "")
    if warning:
      log(warning)
    log(f"Quest on USB: adb reverse tcp:{options.port} tcp:{options.port}, then open the page")
  period, start = 1.0 / options.rate_hz, time.monotonic()
  next_print = 0.0
  try:
    while options.duration_s <= 0 or time.monotonic() - start < options.duration_s:
      t = time.monotonic() - start
      command = source.command(t)
      if t >= next_print:
        next_print = t + options.print_every_s
        loco = np.array2string(command.loco, precision=2, suppress_small=True)
        head = np.array2string(command.head, precision=2, suppress_small=True)
        log(
          f"{t:7.2f}s {'HOLD' if command.hold else 'run '} loco {loco} head {head} "
          f"| {command.status}"
        )
      time.sleep(max(0.0, start + (int(t / period) + 1) * period - time.monotonic()))
  except KeyboardInterrupt:
    pass
  finally:
    source.close()
