"""`cwi sim2sim`: an exported policy in plain MuJoCo (C, CPU; onnxruntime + mujoco, no mjlab or
Warp in the loop), so what a deploy loop does can be tried and watched before a robot is.

The export folder (`cwi export`) holds all it needs: `policy.onnx`, `policy.json` and the scene
mjlab simulated (`policy_scene/scene.xml`); `mjcf` swaps in a user's own robot model, which must
have every joint of `policy.json` (the PD actuators, armature and solver options of training are
put on it). The loop is mjlab's: physics at `physics_dt_s`, the policy every `decimation` physics
steps, targets q* = q0 + action_scale * a held between policy steps and tracked by MuJoCo
position actuators with `kp`, `kd` and force limits +-`effort_limit` (the actuators mjlab builds:
tau = clip(kp (q* - q) - kd qd), evaluated at every physics step, the damping integrated
implicitly as mjlab's `implicitfast` does). Observations come from `cwi.deploy.observation`, the
numpy port of training's, with optional sensor noise and observation / action latency (FIFOs in
policy steps), all seeded; commands only through a `CommandSource`: a script file, the nominal
pose, the keyboard or the teleop server.

Headless (default) prints a status line per simulated second and a summary; `window` opens
MuJoCo's viewer; `video` renders offscreen to PNG frames or an MP4. Every run writes a JSON log
(commands, base height and velocity, tracking errors, falls).
"""

from __future__ import annotations

import json
import math
import os
import struct
import sys
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cwi.deploy.commands import HAND_KEYPOINTS_SIZE, CommandSource, DeployCommand
from cwi.files import write_json

LOG_FORMAT = "cwi.sim2sim_log"
LOG_VERSION = 1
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


@dataclass
class Sim2simOptions:
  export: str
  """The `cwi export` folder (or its `<name>.json`)."""
  name: str = "policy"
  """The export's file stem: `<name>.onnx`, `<name>.json`."""
  mjcf: str | None = None
  """A robot MJCF to run instead of the exported scene (same joint names; training's PD
  actuators, armature and solver options are put on it; a ground plane is added if it has none)."""
  commands: str = "nominal"
  """`nominal` (stand at the nominal pose), a script file (.yaml/.yml/.json of timed keyframes
  {t, v_x, v_y, yaw_rate, height, neck, hands}), `keyboard`, `gamepad` (/dev/input/js0) or
  `teleop` (the headset server; cwi.deploy.teleop)."""
  duration_s: float = 10.0
  """Simulated time; 0 runs until the window is closed or Ctrl-C (window / keyboard / teleop)."""
  mode: Literal["headless", "window"] = "headless"
  realtime: bool = False
  """Pace the loop to the wall clock (always on in the window and with keyboard / teleop)."""
  video: str | None = None
  """Render offscreen: `*.mp4` (needs imageio with ffmpeg, else PNG frames next to it) or a
  folder for PNG frames. Headless machines need MUJOCO_GL=egl or osmesa."""
  video_fps: float = 25.0
  video_size: tuple[int, int] = (640, 480)
  obs_latency_steps: int = 0
  """Policy steps between a sensor reading and the policy seeing it."""
  action_latency_steps: int = 0
  """Policy steps between the policy's action and the motors receiving it."""
  noise: Literal["off", "uniform", "gaussian"] = "off"
  """Additive sensor noise on base_ang_vel, projected_gravity, joint_pos, joint_vel."""
  noise_scale: float = 1.0
  """Times training's uniform half-widths (the Gaussian's standard deviation)."""
  seed: int = 0
  continue_after_fall: bool = False
  """On a fall, put the robot back at its start pose and go on (default: stop the run)."""
  fall_min_height_m: float | None = None
  """A fall: base below this height (default: training's fall termination, policy.json)."""
  fall_max_tilt_deg: float | None = None
  """A fall: base tilted more than this (default: training's, policy.json)."""
  log_file: str | None = None
  """The run's JSON log; default `<export>/sim2sim.json`."""
  quiet: bool = False
  """No status lines (the summary is still printed)."""
  teleop_host: str = "127.0.0.1"
  """`--commands teleop`: the headset server's bind address (not loopback needs a token)."""
  teleop_port: int = 8765
  teleop_token: str | None = None
  teleop_certfile: str | None = None
  teleop_keyfile: str | None = None


# The export folder.


def metadata_path(path: str | Path, name: str = "policy") -> Path:
  """An export's `<name>.json`, given its folder or the file itself."""
  path = Path(path)
  return path if path.suffix == ".json" else path / f"{name}.json"


def load_export(path: str | Path, name: str = "policy") -> tuple[Path, dict]:
  """(folder, metadata) of an export, checked for what sim2sim reads; errors name the file."""
  from cwi.deploy.export import EXPORT_FORMAT, EXPORT_VERSION

  path = Path(path)
  meta_path = metadata_path(path, name)
  if not path.exists():
    raise FileNotFoundError(f"export folder {path} does not exist (run `cwi export` first)")
  if not meta_path.is_file():
    raise FileNotFoundError(f"{meta_path}: no export metadata (run `cwi export` first)")
  try:
    meta = json.loads(meta_path.read_text())
  except json.JSONDecodeError as err:
    raise ValueError(f"{meta_path}: not valid JSON ({err})") from err
  if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
    raise ValueError(f"{meta_path}: field 'format' is not '{EXPORT_FORMAT}'")
  if meta.get("version") != EXPORT_VERSION:
    raise ValueError(
      f"{meta_path}: field 'version' is {meta.get('version')!r}, this cwi reads version "
      f"{EXPORT_VERSION}; re-export the checkpoint with this cwi"
    )
  required = ("observation", "joints", "num_actions", "physics_dt_s", "decimation", "onnx")
  for key in required:
    if key not in meta:
      raise ValueError(f"{meta_path}: field '{key}' is missing")
  for i, joint in enumerate(meta["joints"]):
    for key in ("name", "kp", "kd", "q0", "action_scale", "effort_limit"):
      if key not in joint:
        raise ValueError(f"{meta_path}: field 'joints[{i}].{key}' is missing")
  if len(meta["joints"]) != meta["num_actions"]:
    raise ValueError(
      f"{meta_path}: {len(meta['joints'])} joints but num_actions {meta['num_actions']}"
    )
  onnx = meta_path.parent / meta["onnx"]["file"]
  if not onnx.is_file():
    raise FileNotFoundError(f"{meta_path}: field 'onnx.file': {onnx} does not exist")
  return meta_path.parent, meta


def load_scene(folder: Path, meta: Mapping[str, Any], mjcf: str | Path | None = None):
  """(MjModel, path) of the scene to simulate: the exported one, or `mjcf` with training's
  actuators, armature and solver options put on it. Actuators are rebuilt from `policy.json` in
  every case, in `joints` order, so `ctrl` is the target vector q* as it is."""
  import mujoco

  exported = folder / meta["scene"]["mjcf"] if "scene" in meta else None
  path = Path(mjcf) if mjcf else exported
  if path is None:
    raise ValueError(
      f"{folder}: policy.json has no field 'scene' (exported before scenes were written): "
      "re-export, or pass --mjcf with the robot's model"
    )
  if not path.is_file():
    raise FileNotFoundError(f"MJCF {path} does not exist")
  try:
    spec = mujoco.MjSpec.from_file(str(path))
  except Exception as err:
    raise ValueError(f"{path}: MuJoCo cannot load it ({err})") from err
  prefix = _joint_prefix(spec, meta, path)
  if mjcf:
    _adopt_training_options(spec, meta, exported)
    _ensure_ground(spec)
  for actuator in list(spec.actuators):
    spec.delete(actuator)
  for joint in meta["joints"]:
    target = prefix + joint["name"]
    if "armature" in joint:
      spec.joint(target).armature = joint["armature"]
    _add_position_actuator(spec, target, joint)
  try:
    model = spec.compile()
  except Exception as err:
    raise ValueError(f"{path}: does not compile with the policy's actuators ({err})") from err
  if not math.isclose(model.opt.timestep, meta["physics_dt_s"], rel_tol=1e-9):
    raise ValueError(
      f"{path}: timestep {model.opt.timestep} != policy.json physics_dt_s {meta['physics_dt_s']}"
    )
  return model, path


def _joint_prefix(spec, meta: Mapping[str, Any], path: Path) -> str:
  """ "robot/" for mjlab's scene, "" for a robot's own MJCF; names the first missing joint."""
  names = {j.name for j in spec.joints}
  first = meta["joints"][0]["name"]
  prefix = "robot/" if f"robot/{first}" in names and first not in names else ""
  for joint in meta["joints"]:
    if prefix + joint["name"] not in names:
      raise ValueError(f"{path}: the model has no joint '{joint['name']}' (policy.json joints)")
  return prefix


def _adopt_training_options(spec, meta: Mapping[str, Any], exported: Path | None) -> None:
  import mujoco

  from cwi.deploy.export import SOLVER_OPTIONS

  if exported is not None and exported.is_file():
    trained = mujoco.MjSpec.from_file(str(exported)).option
    for name in SOLVER_OPTIONS:
      setattr(spec.option, name, getattr(trained, name))
  spec.option.timestep = meta["physics_dt_s"]


def _ensure_ground(spec) -> None:
  import mujoco

  if any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.worldbody.geoms):
    return
  spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.01])


def _add_position_actuator(spec, target: str, joint: Mapping[str, Any]) -> None:
  """The actuator mjlab's `BuiltinPositionActuatorCfg` builds (mjlab.utils.spec): force =
  kp (ctrl - q) - kd qd, clamped to +-effort_limit, ctrl not limited."""
  import mujoco

  act = spec.add_actuator(name=target, target=target)
  act.trntype = mujoco.mjtTrn.mjTRN_JOINT
  act.dyntype = mujoco.mjtDyn.mjDYN_NONE
  act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
  act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
  act.gainprm[0] = joint["kp"]
  act.biasprm[1] = -joint["kp"]
  act.biasprm[2] = -joint["kd"]
  act.inheritrange = 0.0
  act.ctrllimited = False
  act.forcelimited = True
  act.forcerange[:] = [-joint["effort_limit"], joint["effort_limit"]]


# Commands.


def nominal_command(meta: Mapping[str, Any], model) -> DeployCommand:
  """Stand still at the nominal pose: zero velocity, the start height (in the command range),
  the neck at q0 and the hand keypoints of the nominal pose (forward kinematics)."""
  import mujoco

  from cwi.deploy.observation import RobotIndex

  index = RobotIndex(model, meta)
  data = mujoco.MjData(model)
  data.qpos[index.qpos_adr] = index.q0
  data.qpos[index.base_qpos_adr + 3 : index.base_qpos_adr + 7] = (1.0, 0.0, 0.0, 0.0)
  mujoco.mj_kinematics(model, data)
  height = float(meta.get("initial_base_height_m", 0.0))
  lo, hi = meta.get("command_ranges", {}).get("base_height", (height, height))
  head = [j["q0"] for j in meta["joints"] if j.get("group") == "head"]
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
  for the first). With `command_ranges` (policy.json's), a locomotion value outside the range the
  policy was trained on is refused, naming the entry."""

  def __init__(
    self,
    path: str | Path,
    nominal: DeployCommand,
    command_ranges: Mapping[str, Sequence[float]] | None = None,
  ) -> None:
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
          lo, hi = (command_ranges or {}).get(SCRIPT_RANGES[name], (-math.inf, math.inf))
          if not lo <= current[k] <= hi:
            raise ValueError(
              f"{where}: field '{name}' = {current[k]} is outside the policy's command range "
              f"[{lo}, {hi}] (policy.json command_ranges.{SCRIPT_RANGES[name]})"
            )
      if "neck" in entry:
        current[4 : 4 + n_head] = _numbers(entry["neck"], n_head, f"{where}: field 'neck'", True)
      if "hands" in entry:
        if entry["hands"] == "nominal":
          current[4 + n_head :] = nominal.hand_keypoints
        else:
          current[4 + n_head :] = _numbers(
            entry["hands"], HAND_KEYPOINTS_SIZE, f"{where}: field 'hands'", False
          )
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


def make_source(
  options: Sim2simOptions, meta_path: Path, meta: Mapping[str, Any], nominal: DeployCommand
) -> CommandSource:
  """The command source `options.commands` names: nominal, keyboard, gamepad, teleop or a
  script file."""
  spec = options.commands
  if spec == "nominal":
    return ConstantSource(nominal)
  if spec in INTERACTIVE_SOURCES:
    try:  # Imported only when asked for: the headset server needs websockets.
      from cwi.deploy.teleop import TeleopOptions, open_source
    except ImportError as err:
      raise ValueError(
        f"--commands {spec} needs cwi.deploy.teleop, which cannot be imported ({err})"
      ) from err
    teleop = TeleopOptions(
      policy=str(meta_path),
      source="xr" if spec == "teleop" else spec,
      host=options.teleop_host,
      port=options.teleop_port,
      token=options.teleop_token,
      certfile=options.teleop_certfile,
      keyfile=options.teleop_keyfile,
    )
    return open_source(teleop)
  return ScriptSource(spec, nominal, meta.get("command_ranges"))


# Offscreen video.


def write_png(path: Path, rgb: np.ndarray) -> None:
  """An (H, W, 3) uint8 image as PNG with the standard library only (no imaging dependency)."""
  h, w, _ = rgb.shape
  raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

  def chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

  header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
  png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6))
  path.write_bytes(png + chunk(b"IEND", b""))


def make_renderer(model, width: int, height: int):
  """mujoco.Renderer, or a RuntimeError saying what to set. mujoco picks its GL backend when it
  is imported (from MUJOCO_GL; glfw by default, which needs a display); when MUJOCO_GL is unset
  and there is no display, EGL is tried before giving up."""
  import mujoco

  model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
  model.vis.global_.offheight = max(model.vis.global_.offheight, height)
  try:
    return mujoco.Renderer(model, height, width)
  except Exception as first:
    error = first
  if not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY"):
    try:
      from mujoco import egl
      from mujoco.rendering.classic import gl_context

      gl_context.GLContext = egl.GLContext
      return mujoco.Renderer(model, height, width)
    except Exception as second:
      error = second
  raise RuntimeError(
    f"offscreen rendering is not available ({type(error).__name__}: {error}); on a machine "
    "without a display set MUJOCO_GL=egl (GPU or Mesa) or MUJOCO_GL=osmesa before running"
  )


class VideoOut:
  """Frames to an MP4 (imageio + ffmpeg) or to numbered PNGs in a folder."""

  def __init__(self, target: str, fps: float, log: Callable[[str], None]) -> None:
    path = Path(target)
    self.writer = None
    self.folder: Path | None = None
    self.frames = 0
    if path.suffix.lower() == ".mp4":
      try:
        import imageio.v2 as imageio

        path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = imageio.get_writer(str(path), fps=fps, macro_block_size=1)
        self.path = path
        return
      except Exception as err:
        self.folder = path.with_suffix("")
        log(f"note: cannot write MP4 ({type(err).__name__}: {err}); PNG frames in {self.folder}")
    self.folder = self.folder or path
    self.folder.mkdir(parents=True, exist_ok=True)
    self.path = self.folder

  def add(self, rgb: np.ndarray) -> None:
    if self.writer is not None:
      self.writer.append_data(rgb)
    else:
      assert self.folder is not None
      write_png(self.folder / f"frame_{self.frames:05d}.png", rgb)
    self.frames += 1

  def close(self) -> None:
    if self.writer is not None:
      self.writer.close()


# The loop.


@dataclass
class StepInfo:
  t: float
  command: DeployCommand
  base_height: float
  base_vel: np.ndarray
  """(3,) v_x, v_y in the heading frame (m/s), yaw rate (rad/s)."""
  tilt: float
  fall: str | None


class Sim2sim:
  """The exported policy in plain MuJoCo, one policy step at a time."""

  def __init__(self, options: Sim2simOptions) -> None:
    import mujoco
    import onnxruntime as ort

    from cwi.deploy.observation import Fifo, Observation, SensorNoise

    self.options = options
    self.folder, self.meta = load_export(options.export, options.name)
    self.model, self.mjcf = load_scene(self.folder, self.meta, options.mjcf)
    self.data = mujoco.MjData(self.model)
    meta = self.meta
    self.decimation = int(meta["decimation"])
    self.dt = float(meta["physics_dt_s"]) * self.decimation
    self.q0 = np.array([j["q0"] for j in meta["joints"]])
    self.scale = np.array([j["action_scale"] for j in meta["joints"]])
    self.observation = Observation(
      meta,
      self.model,
      latency_steps=options.obs_latency_steps,
      noise=SensorNoise(options.noise, options.noise_scale),
      seed=options.seed,
      source=str(self.mjcf),
    )
    self.index = self.observation.index
    self.action_delay = Fifo(options.action_latency_steps)
    session_options = ort.SessionOptions()
    # One core: the policy is small, and threads would contend with the physics.
    session_options.intra_op_num_threads = 1
    session_options.inter_op_num_threads = 1
    self.session = ort.InferenceSession(
      str(self.folder / meta["onnx"]["file"]), session_options, providers=["CPUExecutionProvider"]
    )
    self.input_name = meta["onnx"].get("input", "obs")
    fall = meta.get("fall", {})
    ranges = meta.get("command_ranges", {}).get("base_height", [0.3, 1.0])
    self.fall_height = (
      options.fall_min_height_m
      if options.fall_min_height_m is not None
      else float(fall.get("min_base_height_m", ranges[0] - 0.05))
    )
    self.fall_tilt = (
      math.radians(options.fall_max_tilt_deg)
      if options.fall_max_tilt_deg is not None
      else float(fall.get("max_tilt_rad", math.radians(70.0)))
    )
    self.nominal = nominal_command(meta, self.model)
    self.source = make_source(
      options, metadata_path(options.export, options.name), meta, self.nominal
    )
    self.steps = 0
    self.reset()

  def reset(self) -> None:
    """The start pose: standing at q0, the base at the exported start height, at rest."""
    import mujoco

    d, ix = self.data, self.index
    mujoco.mj_resetData(self.model, d)
    d.qpos[ix.base_qpos_adr : ix.base_qpos_adr + 3] = (0.0, 0.0, self._start_height())
    d.qpos[ix.base_qpos_adr + 3 : ix.base_qpos_adr + 7] = (1.0, 0.0, 0.0, 0.0)
    d.qpos[ix.qpos_adr] = self.q0
    d.ctrl[:] = self.q0
    self.last_action = np.zeros(len(self.q0))
    self.observation.reset()
    self.action_delay.reset()
    # Until the first action comes through, the motors hold q0 (training's reset event
    # `hold_default_targets` does the same for its delayed actuators).
    self.action_delay.push(self.last_action)
    mujoco.mj_forward(self.model, d)

  def _start_height(self) -> float:
    return float(
      self.meta.get("initial_base_height_m", self.data.qpos[self.index.base_qpos_adr + 2])
    )

  def measure(self) -> tuple[float, np.ndarray, float]:
    """Base height, (v_x, v_y) in the heading frame and yaw rate, tilt (rad) of the base."""
    d, ix = self.data, self.index
    rot = ix.base_rot(d)
    lin_w = d.qvel[ix.base_dof_adr : ix.base_dof_adr + 3]  # A free joint's linear velocity: world.
    ang_w = rot @ d.qvel[ix.base_dof_adr + 3 : ix.base_dof_adr + 6]  # Its angular one: local.
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    vel = np.array([c * lin_w[0] + s * lin_w[1], -s * lin_w[0] + c * lin_w[1], ang_w[2]])
    tilt = math.acos(float(np.clip(rot[2, 2], -1.0, 1.0)))
    return float(d.xpos[ix.base_body][2]), vel, tilt

  def step(self) -> StepInfo:
    """One policy step: read the state (derived quantities fresh, as mjlab's forward() before
    its observations), act, then `decimation` physics steps with the targets held."""
    import mujoco

    t = self.steps * self.dt
    mujoco.mj_forward(self.model, self.data)
    height, vel, tilt = self.measure()
    fall = None
    if height < self.fall_height:
      fall = f"base height {height:.3f} m < {self.fall_height:.3f} m"
    elif tilt > self.fall_tilt:
      fall = f"base tilt {math.degrees(tilt):.0f} deg > {math.degrees(self.fall_tilt):.0f} deg"
    command = self.source.command(t)
    obs = self.observation(self.data, command, self.last_action)
    action = self.session.run(None, {self.input_name: obs[None]})[0][0].astype(np.float64)
    self.last_action = action
    self.data.ctrl[:] = self.q0 + self.scale * self.action_delay.push(action)
    for _ in range(self.decimation):
      mujoco.mj_step(self.model, self.data)
    self.steps += 1
    return StepInfo(t, command, height, vel, tilt, fall)

  def close(self) -> None:
    self.source.close()


def run_sim2sim(options: Sim2simOptions, log: Callable[[str], None] = print) -> dict:
  """Run `options`; return (and write) the log's summary."""
  if options.duration_s < 0:
    raise ValueError(f"duration_s must be >= 0, got {options.duration_s}")
  interactive = options.commands in INTERACTIVE_SOURCES
  pace = options.realtime or options.mode == "window" or interactive
  if options.duration_s == 0 and not (options.mode == "window" or interactive):
    raise ValueError("duration_s 0 (run until stopped) needs mode window or keyboard / teleop")
  if options.video and (min(options.video_size) < 1 or options.video_fps <= 0):
    raise ValueError(f"video: size {options.video_size} and fps {options.video_fps} must be > 0")
  sim = Sim2sim(options)
  log_path = Path(options.log_file) if options.log_file else sim.folder / "sim2sim.json"
  viewer = video = renderer = camera = None
  every = 1
  try:
    viewer = _open_viewer(sim) if options.mode == "window" else None
    if options.video:
      video, renderer, camera = _open_video(sim, options, log)
      every = max(1, round(1.0 / (options.video_fps * sim.dt)))
  except BaseException:
    sim.close()  # A teleop server would go on serving otherwise.
    if viewer is not None:
      viewer.close()
    raise
  records: list[dict] = []
  falls: list[dict] = []
  stopped = ""
  max_steps = math.inf if options.duration_s == 0 else round(options.duration_s / sim.dt)
  log(
    f"sim2sim {sim.meta.get('task', '?')}: {sim.mjcf}, {options.commands} commands, "
    f"{sim.dt * 1e3:.0f} ms policy / {sim.dt / sim.decimation * 1e3:.0f} ms physics"
  )
  url = getattr(sim.source, "url", None)
  if url:
    log(f"teleop page: {url}")
  start = time.perf_counter()
  next_status = 1.0
  try:
    while sim.steps < max_steps:
      if viewer is not None and not viewer.is_running():
        stopped = "window closed"
        break
      info = sim.step()
      records.append(_record(info))
      if info.fall is not None:
        falls.append({"t": round(info.t, 4), "reason": info.fall})
        if not options.continue_after_fall:
          stopped = f"fell at t = {info.t:.2f} s ({info.fall})"
          log(f"{stopped}; stopping (--continue-after-fall to go on)")
          break
        log(f"fell at t = {info.t:.2f} s ({info.fall}); back to the start pose")
        sim.reset()
      if viewer is not None:
        viewer.sync()
      if video is not None and (sim.steps - 1) % every == 0:
        renderer.update_scene(sim.data, camera)
        video.add(renderer.render())
      sim_t = sim.steps * sim.dt
      if pace:
        ahead = sim_t - (time.perf_counter() - start)
        if ahead > 0:
          time.sleep(ahead)
      if sim_t >= next_status - 1e-9:
        next_status += 1.0
        if not options.quiet:
          log(_status(info, sim_t, time.perf_counter() - start))
  except KeyboardInterrupt:
    stopped = "interrupted"
  finally:
    wall = time.perf_counter() - start
    sim.close()
    if viewer is not None:
      viewer.close()
    if video is not None:
      video.close()
      renderer.close()
  sim_time = sim.steps * sim.dt
  summary = _summary(records, falls, sim_time, wall, stopped)
  if video is not None:
    summary["video"] = {"path": str(video.path), "frames": video.frames}
  write_json(
    log_path,
    {
      "format": LOG_FORMAT,
      "version": LOG_VERSION,
      "export": str(sim.folder),
      "mjcf": str(sim.mjcf),
      "options": asdict(options),
      "control_period_s": sim.dt,
      "summary": summary,
      "steps": records,
    },
  )
  log(
    f"done: {sim_time:.2f} s simulated in {wall:.2f} s (real-time factor "
    f"{summary['real_time_factor']:.2f}), {len(falls)} fall(s)"
    + (f", stopped: {stopped}" if stopped else "")
    + f"; velocity error {summary['lin_vel_error_mean']:.3f} m/s; log {log_path}"
  )
  return summary


def _record(info: StepInfo) -> dict:
  c = info.command
  return {
    "t": round(info.t, 4),
    "command": [round(float(x), 5) for x in c.loco],
    "head": [round(float(x), 5) for x in c.head],
    "base_height": round(info.base_height, 5),
    "base_vel": [round(float(x), 5) for x in info.base_vel],
    "tilt_rad": round(info.tilt, 5),
    "hold": c.hold,
    "status": c.status,
  }


def _summary(records: Sequence[dict], falls: list, sim_time: float, wall: float, stopped: str):
  if records:
    cmd = np.array([r["command"] for r in records])
    vel = np.array([r["base_vel"] for r in records])
    height = np.array([r["base_height"] for r in records])
    lin = float(np.linalg.norm(cmd[:, :2] - vel[:, :2], axis=1).mean())
    yaw = float(np.abs(cmd[:, 2] - vel[:, 2]).mean())
    h_err = float(np.abs(cmd[:, 3] - height).mean())
  else:
    lin = yaw = h_err = float("nan")
  return {
    "duration_s": round(sim_time, 4),
    "wall_s": round(wall, 4),
    "real_time_factor": sim_time / wall if wall > 0 else float("inf"),
    "policy_steps": len(records),
    "falls": falls,
    "stopped": stopped,
    "lin_vel_error_mean": lin,
    "yaw_rate_error_mean": yaw,
    "height_error_mean": h_err,
  }


def _status(info: StepInfo, sim_t: float, wall: float) -> str:
  c = info.command.loco
  v = info.base_vel
  rtf = sim_t / wall if wall > 0 else float("inf")
  return (
    f"t {sim_t:6.2f} s  rtf {rtf:5.2f}  height {info.base_height:.3f} (cmd {c[3]:.3f}) m  "
    f"v ({v[0]:+.2f}, {v[1]:+.2f}) cmd ({c[0]:+.2f}, {c[1]:+.2f}) m/s  "
    f"yaw rate {v[2]:+.2f} cmd {c[2]:+.2f}  {info.command.status}"
  )


def _open_viewer(sim: Sim2sim):
  if sys.platform.startswith("linux") and not (
    os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
  ):
    raise ValueError("mode window needs a display (DISPLAY is not set); run headless, or --video")
  import mujoco.viewer

  key_callback = getattr(sim.source, "key_callback", None)
  try:
    return mujoco.viewer.launch_passive(sim.model, sim.data, key_callback=key_callback)
  except Exception as err:
    raise ValueError(f"cannot open the MuJoCo viewer ({err}); run headless, or --video") from err


def _open_video(sim: Sim2sim, options: Sim2simOptions, log: Callable[[str], None]):
  import mujoco

  width, height = options.video_size
  renderer = make_renderer(sim.model, width, height)
  camera = mujoco.MjvCamera()
  camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
  camera.trackbodyid = sim.index.base_body
  camera.distance, camera.azimuth, camera.elevation = 3.0, 135.0, -15.0
  return VideoOut(options.video, options.video_fps, log), renderer, camera
