"""Teleoperation: the operator's headset (WebXR page + WebSocket server), keyboard or gamepad as a
`CommandSource` of the student's commands (issue 7). See `messages` for the wire protocol,
`mapping` for calibration, axis convention and shaping, `server` for the safety rules."""

from cwi.deploy.teleop.app import TeleopOptions, load_config, open_source, run_teleop
from cwi.deploy.teleop.gamepad import GamepadSource
from cwi.deploy.teleop.keyboard import KeyboardSource, key_command
from cwi.deploy.teleop.mapping import TeleopConfig, teleop_geometry
from cwi.deploy.teleop.messages import PROTOCOL_VERSION, MessageError, parse_message
from cwi.deploy.teleop.server import TeleopServer

__all__ = [
  "PROTOCOL_VERSION",
  "GamepadSource",
  "KeyboardSource",
  "MessageError",
  "TeleopConfig",
  "TeleopOptions",
  "TeleopServer",
  "key_command",
  "load_config",
  "open_source",
  "parse_message",
  "run_teleop",
  "teleop_geometry",
]
