"""Test inputs without a headset: a small robot description and the page's scripted trajectory.

`scripted_message(s)` is the Python twin of `scripted()` in static/teleop.js (the page's
`?test=1` mode): the same xr message at script time s, so tests can drive the server from
Python or check what the browser sent.
"""

from __future__ import annotations

import math

TEST_START_S = 0.5
"""The script holds still this long (calibration happens there)."""
TEST_EYE_HEIGHT = 1.65
TEST_HAND_HEIGHT = 0.8
TEST_HAND_X = 0.2
TEST_HAND_Z = -0.05
TEST_AMPLITUDE = 0.1
TEST_PERIOD_S = 2.0
TEST_HEAD_YAW = 0.3
TEST_HEAD_PERIOD_S = 4.0
TEST_RAMP_S = 4.0
TEST_RELEASE_S = (5.0, 5.5)
"""Script time (after TEST_START_S) during which the grips (dead-man) are released."""


def scripted_message(s: float) -> dict:
  u = max(0.0, s - TEST_START_S)
  w = math.sin(2 * math.pi * u / TEST_PERIOD_S)
  yaw = TEST_HEAD_YAW * math.sin(2 * math.pi * u / TEST_HEAD_PERIOD_S)
  grip = 0.0 if TEST_RELEASE_S[0] <= u < TEST_RELEASE_S[1] else 1.0
  identity = [0.0, 0.0, 0.0, 1.0]
  return {
    "v": 1,
    "type": "xr",
    "t": s,
    "head": {
      "pos": [0.0, TEST_EYE_HEIGHT, 0.0],
      "quat": [0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)],
    },
    "left": {
      "pos": [-TEST_HAND_X, TEST_HAND_HEIGHT + TEST_AMPLITUDE * w, TEST_HAND_Z],
      "quat": identity,
      "buttons": [0.0, grip, 0.0, 0.0, 0.0, 0.0],
      "axes": [0.0, 0.0, 0.0, -min(u / TEST_RAMP_S, 1.0)],
    },
    "right": {
      "pos": [TEST_HAND_X, TEST_HAND_HEIGHT, TEST_HAND_Z - TEST_AMPLITUDE * w],
      "quat": identity,
      "buttons": [0.0, grip, 0.0, 0.0, 0.0, 0.0],
      "axes": [0.0, 0.0, 0.0, 0.0],
    },
  }


def synthetic_metadata() -> dict:
  """A policy.json's teleop-relevant fields for a made-up robot with round numbers: hands 0.25 m
  either side, 0.1 m ahead of the base, identity orientation; shoulders 0.4 m above the hands;
  arm 0.5 m; a yaw/pitch neck."""
  offsets = [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]]
  identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  return {
    "robot": "synthetic",
    "command_ranges": {
      "lin_vel_x": [-0.5, 1.0],
      "lin_vel_y": [-0.3, 0.3],
      "ang_vel_z": [-1.2, 1.2],
      "base_height": [0.3, 0.9],
    },
    "hand_frames": [
      {"side": "left", "site": "left_hand", "body": "left_hand", "keypoint_offsets": offsets},
      {"side": "right", "site": "right_hand", "body": "right_hand", "keypoint_offsets": offsets},
    ],
    "joints": [
      {"name": "knee_joint", "group": "lower", "lower": -0.1, "upper": 2.0},
      {"name": "head_yaw_joint", "group": "head", "lower": -1.0, "upper": 1.0},
      {"name": "head_pitch_joint", "group": "head", "lower": -0.5, "upper": 0.7},
    ],
    "teleop": {
      "neutral_hand_pos": [[0.1, 0.25, 0.0], [0.1, -0.25, 0.0]],
      "neutral_hand_rot": [identity, identity],
      "shoulders": [[0.1, 0.25, 0.4], [0.1, -0.25, 0.4]],
      "arm_length": 0.5,
      "standing_base_height": 0.8,
    },
  }
