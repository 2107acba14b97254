"""`policy.json`: the exported policy's metadata, as one typed schema.

`cwi export` writes it (`PolicyFile.to_json`), and every deploy program reads it through
`PolicyFile.load` / `from_json`: sim2sim, the numpy observation, the teleop mapping. Reading
validates the whole file before anything runs (types, ranges, sizes, consistency of the observation
layout with the joints); an error names the file, the field and what was expected. The constants
a deploy program must share with training (the sensor noise widths, the fall limits) travel in the
file instead of being copied into deploy code.

Version 2 added `sensor_noise`; version 1 files are still read (their noise widths were the ones in
`V1_SENSOR_NOISE`, which training used when they were written).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

POLICY_FORMAT = "cwi.policy_export"
POLICY_VERSION = 2
READABLE_VERSIONS = (1, 2)

SENSOR_TERMS: tuple[str, ...] = ("base_ang_vel", "projected_gravity", "joint_pos", "joint_vel")
"""The observation terms read from sensors: they get noise and observation latency."""
V1_SENSOR_NOISE: dict[str, float] = {
  "base_ang_vel": 0.2,
  "projected_gravity": 0.05,
  "joint_pos": 0.01,
  "joint_vel": 1.5,
}
"""Training's uniform noise half-widths when version 1 files were written (version 2 files carry
their own, `PolicyFile.sensor_noise`)."""
LOCO_RANGES = ("lin_vel_x", "lin_vel_y", "ang_vel_z", "base_height")
MAX_DECIMATION = 1000


class PolicyFileError(ValueError):
  """A policy.json that does not follow the schema; the message names the file and the field."""


@dataclass(frozen=True)
class PolicyJoint:
  name: str
  group: str
  kp: float
  kd: float
  q0: float
  action_scale: float
  lower: float
  upper: float
  effort_limit: float
  velocity_limit: float
  armature: float = 0.0


@dataclass(frozen=True)
class ObservationTerm:
  name: str
  offset: int
  size: int
  history: int
  frame_size: int
  order: str = "current"
  sensor: str | None = None
  """The MuJoCo sensor a deploy program reads the term from (base_ang_vel)."""


@dataclass(frozen=True)
class ObservationLayout:
  group: str
  size: int
  terms: tuple[ObservationTerm, ...]

  def term(self, name: str) -> ObservationTerm | None:
    return next((t for t in self.terms if t.name == name), None)


@dataclass(frozen=True)
class FallLimits:
  min_base_height_m: float
  max_tilt_rad: float


@dataclass(frozen=True)
class HandFrame:
  side: str
  site: str
  body: str
  keypoint_offsets: tuple[tuple[float, float, float], ...]
  """(3, 3): the three keypoints in the hand site's frame."""


@dataclass(frozen=True)
class OnnxFile:
  file: str
  input: str = "obs"
  output: str = "actions"


@dataclass(frozen=True)
class SceneFile:
  mjcf: str
  entity_prefix: str = "robot/"


@dataclass(frozen=True)
class PolicyFile:
  robot: str
  task: str
  observation: ObservationLayout
  joints: tuple[PolicyJoint, ...]
  physics_dt_s: float
  decimation: int
  command_ranges: dict[str, tuple[float, float]]
  onnx: OnnxFile
  fall: FallLimits
  base_body: str = "base_link"
  initial_base_height_m: float = 0.0
  hand_frames: tuple[HandFrame, ...] = ()
  sensor_noise: dict[str, float] = field(default_factory=lambda: dict(V1_SENSOR_NOISE))
  scene: SceneFile | None = None
  teleop: dict[str, Any] | None = None
  """The robot geometry of the teleop mapping (`cwi.deploy.teleop.mapping`, which checks it)."""
  checkpoint: dict[str, Any] = field(default_factory=dict)
  """Provenance of the exported checkpoint (path, hash, iteration, versions)."""
  onnx_check_max_abs_error: float | None = None
  extra: dict[str, Any] = field(default_factory=dict)
  """Fields this cwi does not know (written by a newer one), kept as they are."""

  @property
  def num_actions(self) -> int:
    return len(self.joints)

  @property
  def control_period_s(self) -> float:
    return self.physics_dt_s * self.decimation

  @property
  def head_joints(self) -> tuple[PolicyJoint, ...]:
    return tuple(j for j in self.joints if j.group == "head")

  # Writing.

  def to_json(self) -> dict[str, Any]:
    out: dict[str, Any] = {
      "format": POLICY_FORMAT,
      "version": POLICY_VERSION,
      "robot": self.robot,
      "task": self.task,
      "observation": {
        "group": self.observation.group,
        "size": self.observation.size,
        "terms": [_without_none(asdict(t)) for t in self.observation.terms],
      },
      "num_actions": self.num_actions,
      "action": "joint position targets q* = q0 + action_scale * a, in `joints` order",
      "joints": [asdict(j) for j in self.joints],
      "control_period_s": self.control_period_s,
      "physics_dt_s": self.physics_dt_s,
      "decimation": self.decimation,
      "command_ranges": {k: list(v) for k, v in self.command_ranges.items()},
      "base_body": self.base_body,
      "initial_base_height_m": self.initial_base_height_m,
      "fall": asdict(self.fall),
      "sensor_noise": dict(self.sensor_noise),
      "hand_frames": [
        {**asdict(f), "keypoint_offsets": [list(p) for p in f.keypoint_offsets]}
        for f in self.hand_frames
      ],
      "onnx": asdict(self.onnx),
      "checkpoint": self.checkpoint,
      "onnx_check_max_abs_error": self.onnx_check_max_abs_error,
    }
    if self.scene is not None:
      out["scene"] = asdict(self.scene)
    if self.teleop is not None:
      out["teleop"] = self.teleop
    return {**self.extra, **out}

  def write(self, path: str | Path) -> Path:
    from cwi.files import write_json

    return write_json(path, self.to_json())

  # Reading.

  @classmethod
  def load(cls, path: str | Path) -> PolicyFile:
    """Read and validate a policy.json; PolicyFileError names the file and the field."""
    path = Path(path)
    try:
      text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
      raise PolicyFileError(f"{path}: not UTF-8 text (byte {err.start})") from None
    try:
      data = json.loads(text)
    except json.JSONDecodeError as err:
      raise PolicyFileError(f"{path}: not valid JSON ({err})") from None
    return cls.from_json(data, source=str(path))

  @classmethod
  def from_json(cls, data: Any, source: str = "policy.json") -> PolicyFile:
    r = _Reader(source)
    if not isinstance(data, dict):
      raise PolicyFileError(f"{source}: expected a JSON object, got {type(data).__name__}")
    if data.get("format") != POLICY_FORMAT:
      raise r.error("format", f"'{POLICY_FORMAT}'", data.get("format"))
    version = data.get("version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
      raise PolicyFileError(
        f"{source}: field 'version' is {version!r}; this cwi reads versions "
        f"{list(READABLE_VERSIONS)}: re-export the checkpoint with this cwi"
      )
    joints = tuple(_joint(r, j, f"joints[{i}]") for i, j in enumerate(r.list(data, "joints", 1)))
    names = [j.name for j in joints]
    duplicate = next((n for n in names if names.count(n) > 1), None)
    if duplicate is not None:
      raise PolicyFileError(f"{source}: field 'joints': joint '{duplicate}' is listed twice")
    if "num_actions" in data and r.integer(data, "num_actions", 0) != len(joints):
      raise PolicyFileError(
        f"{source}: field 'num_actions' is {data['num_actions']} but 'joints' lists {len(joints)}"
      )
    physics_dt = r.number(data, "physics_dt_s", lo=1e-5, hi=0.1, open_lo=False)
    decimation = r.integer(data, "decimation", 1, MAX_DECIMATION)
    if "control_period_s" in data:
      period = r.number(data, "control_period_s", lo=0.0, open_lo=True)
      if not math.isclose(period, physics_dt * decimation, rel_tol=1e-6):
        raise PolicyFileError(
          f"{source}: field 'control_period_s' = {period} is not physics_dt_s x decimation "
          f"= {physics_dt * decimation}"
        )
    ranges = _ranges(r, r.mapping(data, "command_ranges"))
    observation = _observation(r, r.mapping(data, "observation"), len(joints))
    fall_in = r.mapping(data, "fall") if "fall" in data else {}
    lo_height = ranges["base_height"][0]
    fall = FallLimits(
      r.number(fall_in, "min_base_height_m", "fall.", lo=-1.0, hi=10.0, default=lo_height - 0.05),
      r.number(fall_in, "max_tilt_rad", "fall.", lo=0.0, hi=math.pi, default=math.radians(70)),
    )
    noise = dict(V1_SENSOR_NOISE)
    if version >= 2 or "sensor_noise" in data:
      noise_in = r.mapping(data, "sensor_noise")
      noise = {
        name: r.number(noise_in, name, "sensor_noise.", lo=0.0, hi=100.0) for name in SENSOR_TERMS
      }
    onnx_in = r.mapping(data, "onnx")
    onnx = OnnxFile(
      r.string(onnx_in, "file", "onnx."),
      r.string(onnx_in, "input", "onnx.", default="obs"),
      r.string(onnx_in, "output", "onnx.", default="actions"),
    )
    scene = None
    if "scene" in data:
      scene_in = r.mapping(data, "scene")
      scene = SceneFile(
        r.string(scene_in, "mjcf", "scene."),
        r.string(scene_in, "entity_prefix", "scene.", default="robot/", empty=True),
      )
    frames = tuple(
      _hand_frame(r, f, f"hand_frames[{i}]")
      for i, f in enumerate(r.list(data, "hand_frames", 0, default=[]))
    )
    teleop = data.get("teleop")
    if teleop is not None and not isinstance(teleop, dict):
      raise r.error("teleop", "an object", teleop)
    checkpoint = data.get("checkpoint", {})
    if not isinstance(checkpoint, dict):
      raise r.error("checkpoint", "an object", checkpoint)
    check = data.get("onnx_check_max_abs_error")
    known = {
      "format", "version", "robot", "task", "observation", "num_actions", "action", "joints",
      "control_period_s", "physics_dt_s", "decimation", "command_ranges", "base_body",
      "initial_base_height_m", "fall", "sensor_noise", "hand_frames", "onnx", "scene", "teleop",
      "checkpoint", "onnx_check_max_abs_error",
    }  # fmt: skip
    return cls(
      robot=r.string(data, "robot"),
      task=r.string(data, "task", default=""),
      observation=observation,
      joints=joints,
      physics_dt_s=physics_dt,
      decimation=decimation,
      command_ranges=ranges,
      onnx=onnx,
      fall=fall,
      base_body=r.string(data, "base_body", default="base_link"),
      initial_base_height_m=r.number(data, "initial_base_height_m", lo=0.0, hi=10.0, default=0.0),
      hand_frames=frames,
      sensor_noise=noise,
      scene=scene,
      teleop=teleop,
      checkpoint=checkpoint,
      onnx_check_max_abs_error=None
      if check is None
      else r.number(data, "onnx_check_max_abs_error"),
      extra={k: v for k, v in data.items() if k not in known},
    )


def _without_none(d: dict) -> dict:
  return {k: v for k, v in d.items() if v is not None}


_REQUIRED: Any = object()


class _Reader:
  """Typed field access with errors that name the file and the field. A field given a default is
  optional: missing, it takes the default; present, it is checked like a required one."""

  def __init__(self, source: str) -> None:
    self.source = source

  def error(self, name: str, expected: str, got: Any) -> PolicyFileError:
    shown = repr(got)
    if len(shown) > 60:
      shown = shown[:57] + "..."
    return PolicyFileError(f"{self.source}: field '{name}': expected {expected}, got {shown}")

  def _missing(self, name: str) -> PolicyFileError:
    return PolicyFileError(f"{self.source}: field '{name}' is missing")

  def number(
    self,
    d: Mapping,
    key: str,
    prefix: str = "",
    *,
    lo: float = -math.inf,
    hi: float = math.inf,
    open_lo: bool = False,
    finite: bool = True,
    default: Any = _REQUIRED,
  ) -> float:
    if key not in d:
      if default is _REQUIRED:
        raise self._missing(prefix + key)
      return default
    value = d[key]
    ok = isinstance(value, int | float) and not isinstance(value, bool) and not math.isnan(value)
    ok = ok and (math.isfinite(value) or not finite)
    if not (ok and (lo < value if open_lo else lo <= value) and value <= hi):
      kind = "a finite number" if finite else "a number"
      bounds = (
        f" in {'(' if open_lo else '['}{lo:g}, {hi:g}]" if lo > -math.inf or hi < math.inf else ""
      )
      raise self.error(prefix + key, kind + bounds, value)
    return float(value)

  def integer(self, d: Mapping, key: str, lo: int, hi: int = 1 << 30, prefix: str = "") -> int:
    if key not in d:
      raise self._missing(prefix + key)
    value = d[key]
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
      raise self.error(prefix + key, f"an integer in [{lo}, {hi}]", value)
    return value

  def string(
    self, d: Mapping, key: str, prefix: str = "", *, default: Any = _REQUIRED, empty: bool = False
  ) -> str:
    if key not in d:
      if default is _REQUIRED:
        raise self._missing(prefix + key)
      return default
    value = d[key]
    if not isinstance(value, str) or (not value and not empty):
      raise self.error(prefix + key, "a string" if empty else "a non-empty string", value)
    return value

  def mapping(self, d: Mapping, key: str, prefix: str = "") -> Mapping:
    if key not in d:
      raise self._missing(prefix + key)
    if not isinstance(d[key], dict):
      raise self.error(prefix + key, "an object", d[key])
    return d[key]

  def list(
    self, d: Mapping, key: str, min_len: int, prefix: str = "", default: Any = _REQUIRED
  ) -> list:
    if key not in d:
      if default is _REQUIRED:
        raise self._missing(prefix + key)
      return default
    value = d[key]
    if not isinstance(value, list) or len(value) < min_len:
      raise self.error(prefix + key, f"a list of at least {min_len} entries", value)
    return value


def _joint(r: _Reader, j: Any, where: str) -> PolicyJoint:
  if not isinstance(j, dict):
    raise r.error(where, "a joint object", j)
  p = f"{where}."
  lower = r.number(j, "lower", p, default=-math.inf)
  upper = r.number(j, "upper", p, default=math.inf)
  joint = PolicyJoint(
    name=r.string(j, "name", p),
    group=r.string(j, "group", p, default="", empty=True),
    kp=r.number(j, "kp", p, lo=0.0, hi=1e6),
    kd=r.number(j, "kd", p, lo=0.0, hi=1e5),
    q0=r.number(j, "q0", p, lo=-100.0, hi=100.0),
    action_scale=r.number(j, "action_scale", p, lo=0.0, hi=100.0),
    lower=lower,
    upper=upper,
    effort_limit=r.number(j, "effort_limit", p, lo=0.0, hi=1e5, open_lo=True),
    velocity_limit=r.number(j, "velocity_limit", p, lo=0.0, finite=False, default=math.inf),
    armature=r.number(j, "armature", p, lo=0.0, hi=1e3, default=0.0),
  )
  if joint.lower > joint.upper:
    raise PolicyFileError(f"{r.source}: field '{where}': lower {lower} > upper {upper}")
  return joint


def _ranges(r: _Reader, ranges: Mapping) -> dict[str, tuple[float, float]]:
  out = {}
  for name in ranges:
    value = ranges[name]
    where = f"command_ranges.{name}"
    ok = (
      isinstance(value, list)
      and len(value) == 2
      and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
      and all(math.isfinite(v) for v in value)
      and value[0] <= value[1]
    )
    if not ok:
      raise r.error(where, "[lo, hi] with finite lo <= hi", value)
    out[name] = (float(value[0]), float(value[1]))
  missing = [n for n in LOCO_RANGES if n not in out]
  if missing:
    raise PolicyFileError(f"{r.source}: field 'command_ranges.{missing[0]}' is missing")
  return out


def _observation(r: _Reader, obs: Mapping, num_joints: int) -> ObservationLayout:
  size = r.integer(obs, "size", 1, prefix="observation.")
  terms, offset = [], 0
  for i, t in enumerate(r.list(obs, "terms", 1, "observation.")):
    where = f"observation.terms[{i}]"
    if not isinstance(t, dict):
      raise r.error(where, "a term object", t)
    p = f"{where}."
    term = ObservationTerm(
      name=r.string(t, "name", p),
      offset=r.integer(t, "offset", 0, prefix=p),
      size=r.integer(t, "size", 1, prefix=p),
      history=r.integer(t, "history", 1, 10_000, prefix=p),
      frame_size=r.integer(t, "frame_size", 1, prefix=p),
      order=r.string(t, "order", p, default="current"),
      sensor=r.string(t, "sensor", p) if "sensor" in t else None,
    )
    if term.offset != offset:
      raise PolicyFileError(
        f"{r.source}: field '{p}offset' is {term.offset}, expected {offset} (terms are consecutive)"
      )
    if term.frame_size * term.history != term.size:
      raise PolicyFileError(
        f"{r.source}: field '{p}size' is {term.size}, expected frame_size x history = "
        f"{term.frame_size * term.history}"
      )
    per_joint = term.name in ("joint_pos", "joint_vel", "last_action")
    if per_joint and term.frame_size != num_joints:
      raise PolicyFileError(
        f"{r.source}: field '{p}frame_size' is {term.frame_size}, expected {num_joints} "
        f"(one per joint of 'joints')"
      )
    terms.append(term)
    offset += term.size
  if offset != size:
    raise PolicyFileError(
      f"{r.source}: field 'observation.size' is {size}, the terms add up to {offset}"
    )
  return ObservationLayout(
    r.string(obs, "group", "observation.", default="actor"), size, tuple(terms)
  )


def _hand_frame(r: _Reader, f: Any, where: str) -> HandFrame:
  if not isinstance(f, dict):
    raise r.error(where, "a hand frame object", f)
  p = f"{where}."
  offsets = f.get("keypoint_offsets")
  ok = (
    isinstance(offsets, list)
    and len(offsets) == 3
    and all(isinstance(row, list) and len(row) == 3 for row in offsets)
    and all(
      isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
      for row in offsets
      for v in row
    )
  )
  if not ok:
    raise r.error(p + "keypoint_offsets", "3 x 3 finite numbers", offsets)
  return HandFrame(
    side=r.string(f, "side", p),
    site=r.string(f, "site", p),
    body=r.string(f, "body", p, default="", empty=True),
    keypoint_offsets=tuple(tuple(float(v) for v in row) for row in offsets),  # type: ignore[misc]
  )
