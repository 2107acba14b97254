"""The commands a deployed student acts on, and where they come from.

`DeployCommand` is exactly what the student's command inputs hold in training (`cwi.tasks.env_cfg`):
`loco` is g_l = [v_x, v_y, yaw rate, base height] (the `loco_command` term), `head` the neck joint
targets in the robot's `head_joints` order (the `head_command` term; empty on robots without a
head) and `hand_keypoints` the 18-D hand keypoint triples in the robot's base frame (the
`hand_keypoints` term: per hand in `hand_frames` order, its three keypoints, xyz each).

A `CommandSource` gives one per policy step: a script file, the keyboard, or the teleop server.
Sim2sim (`cwi sim2sim`) and a real deploy loop read commands only through this protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

HAND_KEYPOINTS_SIZE = 18
"""Two hands x three keypoints x xyz."""


@dataclass
class DeployCommand:
  loco: np.ndarray
  """(4,) v_x (m/s), v_y (m/s), yaw rate (rad/s), base height (m)."""
  head: np.ndarray
  """(len(head_joints),) neck joint targets (rad)."""
  hand_keypoints: np.ndarray
  """(18,) hand keypoints in the base frame (m)."""
  hold: bool = False
  """True while the source falls back to its safe hold (no fresh input, dead-man released)."""
  status: str = ""
  """A short human-readable state of the source (shown by viewers and logs)."""
  extra: dict = field(default_factory=dict)

  def __post_init__(self) -> None:
    self.loco = np.asarray(self.loco, dtype=np.float64).reshape(-1)
    self.head = np.asarray(self.head, dtype=np.float64).reshape(-1)
    self.hand_keypoints = np.asarray(self.hand_keypoints, dtype=np.float64).reshape(-1)
    if self.loco.shape != (4,):
      raise ValueError(f"DeployCommand.loco: expected 4 values, got {self.loco.shape}")
    if self.hand_keypoints.shape != (HAND_KEYPOINTS_SIZE,):
      raise ValueError(
        f"DeployCommand.hand_keypoints: expected {HAND_KEYPOINTS_SIZE} values, "
        f"got {self.hand_keypoints.shape}"
      )
    for name in ("loco", "head", "hand_keypoints"):
      if not np.all(np.isfinite(getattr(self, name))):
        raise ValueError(f"DeployCommand.{name}: non-finite value")


class CommandSource(Protocol):
  """Anything that gives the student's commands at policy time `t` (s since start)."""

  def command(self, t: float) -> DeployCommand: ...

  def close(self) -> None: ...
