"""Where `cwi sim2sim` gets its commands from: the nominal pose, a timed script file, or (imported
when asked for) the keyboard, a gamepad or the teleop server; all give `DeployCommand`s through
the `CommandSource` protocol."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cwi.deploy.commands import HAND_KEYPOINTS_SIZE, DeployCommand
from cwi.deploy.policy_file import PolicyFile

SCRIPT_FIELDS = ("t", "v_x", "v_y", "yaw_rate", "height", "neck", "hands")
SCRIPT_RANGES = {
  "v_x": "lin_vel_x",
  "v_y": "lin_vel_y",
  "yaw_rate": "ang_vel_z",
  "height": "base_height",
}
"""The policy.json command range of each locomotion field of a script."""
INTERACTIVE_SOURCES = ("keyboard", "gamepad", "teleop")
"""`--commands` that a person drives live (the loop is paced to the wall clock)."""


@dataclass(frozen=True)
class ScriptLimits:
  """What a script's values are checked against (`ScriptLimits.of` a policy): the locomotion
  command ranges the policy was trained on, the neck joints' ranges, and each hand's reach (its
  keypoints within `reach` of its shoulder, base frame)."""

  loco: Mapping[str, Sequence[float]] = field(default_factory=dict)
  neck: Sequence[tuple[float, float]] = ()
  shoulders: np.ndarray | None = None
  """(2, 3) left, right shoulder in the base frame at the nominal pose."""
  reach: np.ndarray | None = None
  """(2,) arm length plus the largest keypoint offset, per hand."""

  @classmethod
  def of(cls, policy: PolicyFile) -> ScriptLimits:
    shoulders = reach = None
    geometry = policy.teleop or {}
    if "shoulders" in geometry and "arm_length" in geometry and len(policy.hand_frames) == 2:
      shoulders = np.asarray(geometry["shoulders"], dtype=np.float64).reshape(2, 3)
      offsets = [
        np.linalg.norm(np.asarray(f.keypoint_offsets), axis=1).max() for f in policy.hand_frames
      ]
      arm = np.broadcast_to(np.asarray(geometry["arm_length"], dtype=np.float64), (2,))
      reach = arm + np.asarray(offsets)
    return cls(
      loco=policy.command_ranges,
      neck=tuple((j.lower, j.upper) for j in policy.head_joints),
      shoulders=shoulders,
      reach=reach,
    )

  def check_neck(self, values: np.ndarray, where: str) -> None:
    for k, (value, (lo, hi)) in enumerate(zip(values, self.neck, strict=False)):
      if not lo <= value <= hi:
        raise ValueError(
          f"{where}: field 'neck'[{k}] = {value} is outside the neck joint's range [{lo}, {hi}] "
          "(policy.json joints)"
        )

  def check_hands(self, keypoints: np.ndarray, where: str) -> None:
    if self.shoulders is None or self.reach is None:
      return
    points = keypoints.reshape(2, 3, 3)
    for hand, side in enumerate(("left", "right")):
      distance = np.linalg.norm(points[hand] - self.shoulders[hand], axis=1).max()
      if distance > self.reach[hand]:
        raise ValueError(
          f"{where}: field 'hands': a {side}-hand keypoint is {distance:.3f} m from the {side} "
          f"shoulder, beyond the hand's reach {self.reach[hand]:.3f} m (policy.json teleop "
          "arm_length)"
        )


def nominal_command(policy: PolicyFile, model) -> DeployCommand:
  """Stand still at the nominal pose: zero velocity, the start height (in the command range),
  the neck at q0 and the hand keypoints of the nominal pose (forward kinematics)."""
  import mujoco

  from cwi.deploy.observation import RobotIndex

  index = RobotIndex(model, policy)
  data = mujoco.MjData(model)
  data.qpos[index.qpos_adr] = index.q0
  data.qpos[index.base_qpos_adr + 3 : index.base_qpos_adr + 7] = (1.0, 0.0, 0.0, 0.0)
  mujoco.mj_kinematics(model, data)
  height = policy.initial_base_height_m
  lo, hi = policy.command_ranges["base_height"]
  head = [j.q0 for j in policy.head_joints]
  return DeployCommand(
    loco=np.array([0.0, 0.0, 0.0, float(np.clip(height, lo, hi))]),
    head=np.array(head),
    hand_keypoints=index.hand_keypoints(data),
    status="nominal",
  )


class ConstantSource:
  """The same command at every step (the nominal pose by default)."""

  def __init__(self, command: DeployCommand) -> None:
    self._command = command

  def command(self, t: float) -> DeployCommand:
    return self._command

  def close(self) -> None:
    pass


class ScriptSource:
  """Timed keyframes from a YAML or JSON file, linearly interpolated in time, held before the
  first and after the last. A file is a list of keyframes (or {"keyframes": [...]}); a keyframe
  has `t` (s, non-decreasing) and any of v_x, v_y (m/s), yaw_rate (rad/s), height (m), neck (one
  number per head joint, or one for all), hands ("nominal" or 18 numbers: the base-frame hand
  keypoints); a field left out keeps its value from the keyframe before (the nominal command's
  for the first). With `limits` (`ScriptLimits.of(policy)`), a value outside what the policy was
  trained on (a locomotion command range, a neck joint's range, a hand's reach) is refused,
  naming the entry and the field."""

  def __init__(
    self, path: str | Path, nominal: DeployCommand, limits: ScriptLimits | None = None
  ) -> None:
    limits = limits or ScriptLimits()
    self.path = Path(path)
    entries = _read_script(self.path)
    rows, times = [], []
    current = _flat(nominal)
    n_head = nominal.head.shape[0]
    for i, entry in enumerate(entries):
      where = f"{self.path}: entry {i}"
      if not isinstance(entry, dict):
        raise ValueError(f"{where}: expected a mapping of fields, got {type(entry).__name__}")
      unknown = sorted(set(entry) - set(SCRIPT_FIELDS))
      if unknown:
        raise ValueError(
          f"{where}: unknown field '{unknown[0]}' (fields: {', '.join(SCRIPT_FIELDS)})"
        )
      if "t" not in entry:
        raise ValueError(f"{where}: field 't' is missing")
      t = _number(entry["t"], f"{where}: field 't'")
      if t < 0 or (times and t < times[-1]):
        raise ValueError(f"{where}: field 't' must be >= 0 and not before the entry above")
      current = current.copy()
      for k, name in enumerate(("v_x", "v_y", "yaw_rate", "height")):
        if name in entry:
          current[k] = _number(entry[name], f"{where}: field '{name}'")
          lo, hi = limits.loco.get(SCRIPT_RANGES[name], (-math.inf, math.inf))
          if not lo <= current[k] <= hi:
            raise ValueError(
              f"{where}: field '{name}' = {current[k]} is outside the policy's command range "
              f"[{lo}, {hi}] (policy.json command_ranges.{SCRIPT_RANGES[name]})"
            )
      if "neck" in entry:
        current[4 : 4 + n_head] = _numbers(entry["neck"], n_head, f"{where}: field 'neck'", True)
        limits.check_neck(current[4 : 4 + n_head], where)
      if "hands" in entry:
        if entry["hands"] == "nominal":
          current[4 + n_head :] = nominal.hand_keypoints
        else:
          current[4 + n_head :] = _numbers(
            entry["hands"], HAND_KEYPOINTS_SIZE, f"{where}: field 'hands'", False
          )
          limits.check_hands(current[4 + n_head :], where)
      times.append(t)
      rows.append(current)
    if not rows:
      raise ValueError(f"{self.path}: no keyframes")
    self.times = np.array(times)
    self.values = np.stack(rows)
    self.n_head = n_head

  def command(self, t: float) -> DeployCommand:
    i = int(np.searchsorted(self.times, t, side="right"))
    if i == 0:
      row = self.values[0]
    elif i == len(self.times):
      row = self.values[-1]
    else:
      t0, t1 = self.times[i - 1], self.times[i]
      w = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
      row = (1.0 - w) * self.values[i - 1] + w * self.values[i]
    h = self.n_head
    return DeployCommand(row[:4], row[4 : 4 + h], row[4 + h :], status=f"script {self.path.name}")

  def close(self) -> None:
    pass


def _flat(c: DeployCommand) -> np.ndarray:
  return np.concatenate([c.loco, c.head, c.hand_keypoints])


def _read_script(path: Path) -> list:
  if not path.is_file():
    raise FileNotFoundError(f"command script {path} does not exist")
  text = path.read_text()
  try:
    if path.suffix.lower() == ".json":
      data = json.loads(text)
    else:
      import yaml

      data = yaml.safe_load(text)
  except Exception as err:
    raise ValueError(f"{path}: cannot parse it ({err})") from err
  if isinstance(data, dict) and "keyframes" in data:
    data = data["keyframes"]
  if not isinstance(data, list):
    raise ValueError(f"{path}: expected a list of keyframes (or {{keyframes: [...]}})")
  return data


def _number(value: Any, where: str) -> float:
  if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
    raise ValueError(f"{where}: expected a finite number, got {value!r}")
  return float(value)


def _numbers(value: Any, n: int, where: str, broadcast: bool) -> np.ndarray:
  if broadcast and isinstance(value, int | float) and not isinstance(value, bool):
    return np.full(n, _number(value, where))
  if not isinstance(value, list) or len(value) != n:
    raise ValueError(f"{where}: expected {n} numbers, got {value!r}")
  return np.array([_number(v, f"{where}[{k}]") for k, v in enumerate(value)])
