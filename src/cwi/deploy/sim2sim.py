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

import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from cwi.deploy.commands import CommandSource, DeployCommand
from cwi.deploy.policy_file import PolicyFile
from cwi.deploy.scene import load_scene
from cwi.deploy.sources import (
  INTERACTIVE_SOURCES,
  ConstantSource,
  ScriptLimits,
  ScriptSource,
  nominal_command,
)
from cwi.deploy.video import open_video
from cwi.files import write_json

if TYPE_CHECKING:
  import onnxruntime

LOG_FORMAT = "cwi.sim2sim_log"
LOG_VERSION = 1


class SimulationDiverged(RuntimeError):
  """The physics or the policy produced a non-finite value (or MuJoCo reset a diverged state):
  the run failed, whatever the fall count says."""


@dataclass
class Sim2simOptions:
  export: str | None = None
  """The `cwi export` folder (or its `<name>.json`); default: the trained Oli student shipped with
  the project (`cwi.examples.shipped_policy`)."""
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
  """The run's JSON log; default `<export>/sim2sim.json` (`./sim2sim.json` for the shipped
  policy, whose folder belongs to the installed package)."""
  quiet: bool = False
  """No status lines (the summary is still printed)."""
  teleop_host: str = "127.0.0.1"
  """`--commands teleop`: the headset server's bind address (not loopback needs a token and
  TLS: --teleop-certfile/--teleop-keyfile)."""
  teleop_port: int = 8765
  teleop_token: str | None = None
  teleop_certfile: str | None = None
  teleop_keyfile: str | None = None
  teleop_insecure_no_tls: bool = False
  """Off loopback without TLS: the token and the stream cross the network in clear."""


def make_source(
  options: Sim2simOptions, meta_path: Path, policy: PolicyFile, nominal: DeployCommand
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
      insecure_no_tls=options.teleop_insecure_no_tls,
    )
    return open_source(teleop)
  return ScriptSource(spec, nominal, ScriptLimits.of(policy))


# The export folder.


def metadata_path(path: str | Path, name: str = "policy") -> Path:
  """An export's `<name>.json`, given its folder or the file itself."""
  path = Path(path)
  return path if path.suffix == ".json" else path / f"{name}.json"


def load_export(path: str | Path, name: str = "policy") -> tuple[Path, PolicyFile]:
  """(folder, policy) of an export, its policy.json validated (`PolicyFile`) and its ONNX file
  present; errors name the file and the field."""
  path = Path(path)
  meta_path = metadata_path(path, name)
  if not path.exists():
    raise FileNotFoundError(f"export folder {path} does not exist (run `cwi export` first)")
  if not meta_path.is_file():
    raise FileNotFoundError(f"{meta_path}: no export metadata (run `cwi export` first)")
  policy = PolicyFile.load(meta_path)
  onnx = meta_path.parent / policy.onnx.file
  if not onnx.is_file():
    raise FileNotFoundError(f"{meta_path}: field 'onnx.file': {onnx} does not exist")
  return meta_path.parent, policy


def open_onnx(path: Path, input_name: str, obs_size: int, num_actions: int):
  """An onnxruntime session of the policy, checked to map (1, obs_size) to (1, num_actions)."""
  import onnxruntime as ort

  options = ort.SessionOptions()
  # One core: the policy is small, and threads would contend with the physics.
  options.intra_op_num_threads = 1
  options.inter_op_num_threads = 1
  try:
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    out = run_onnx(session, input_name, np.zeros((1, obs_size), dtype=np.float32))
  except Exception as err:
    first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    raise ValueError(f"{path}: onnxruntime cannot run it as this policy ({first[:200]})") from None
  if out.shape != (1, num_actions):
    raise ValueError(f"{path}: outputs {out.shape}, policy.json says (1, {num_actions})")
  return session


def run_onnx(session: onnxruntime.InferenceSession, input_name: str, x: np.ndarray) -> np.ndarray:
  """The policy's output for the batch `x`: its first output, a dense array (onnxruntime types
  an output as any of its value kinds: sparse tensors, sequences, maps)."""
  out = session.run(None, {input_name: x})[0]
  if not isinstance(out, np.ndarray):
    raise TypeError(f"the policy's output is a {type(out).__name__}, not a dense tensor")
  return out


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


def export_of(options: Sim2simOptions) -> str:
  """The export `options` run: theirs, else the shipped Oli student."""
  if options.export is not None:
    return options.export
  from cwi.examples import shipped_policy

  return str(shipped_policy("oli"))


class Sim2sim:
  """The exported policy in plain MuJoCo, one policy step at a time."""

  def __init__(self, options: Sim2simOptions) -> None:
    import mujoco

    from cwi.deploy.observation import Fifo, Observation, SensorNoise

    self.options = options
    export = export_of(options)
    self.folder, self.policy = load_export(export, options.name)
    policy = self.policy
    self.model, self.mjcf = load_scene(self.folder, policy, options.mjcf)
    self.data = mujoco.MjData(self.model)
    self.decimation = policy.decimation
    self.dt = policy.control_period_s
    self.q0 = np.array([j.q0 for j in policy.joints])
    self.scale = np.array([j.action_scale for j in policy.joints])
    self.observation = Observation(
      policy,
      self.model,
      latency_steps=options.obs_latency_steps,
      noise=SensorNoise(options.noise, options.noise_scale),
      seed=options.seed,
      source=str(self.mjcf),
    )
    self.index = self.observation.index
    self.action_delay = Fifo(options.action_latency_steps)
    self.input_name = policy.onnx.input
    self.session = open_onnx(
      self.folder / policy.onnx.file, self.input_name, policy.observation.size, policy.num_actions
    )
    self.fall_height = (
      options.fall_min_height_m
      if options.fall_min_height_m is not None
      else policy.fall.min_base_height_m
    )
    self.fall_tilt = (
      math.radians(options.fall_max_tilt_deg)
      if options.fall_max_tilt_deg is not None
      else policy.fall.max_tilt_rad
    )
    self.nominal = nominal_command(policy, self.model)
    self.source = make_source(options, metadata_path(export, options.name), policy, self.nominal)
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
    return self.policy.initial_base_height_m or float(self.data.qpos[self.index.base_qpos_adr + 2])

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
    action = run_onnx(self.session, self.input_name, obs[None])[0].astype(np.float64)
    if not np.all(np.isfinite(action)):
      raise SimulationDiverged(f"t = {t:.2f} s: the policy output a non-finite action")
    self.last_action = action
    self.data.ctrl[:] = self.q0 + self.scale * self.action_delay.push(action)
    for _ in range(self.decimation):
      mujoco.mj_step(self.model, self.data)
    self._check_state(t)
    self.steps += 1
    return StepInfo(t, command, height, vel, tilt, fall)

  def _check_state(self, t: float) -> None:
    """MuJoCo resets a state whose positions, velocities or accelerations blow up (and warns):
    both that reset and a non-finite state end the run as diverged."""
    import mujoco

    d = self.data
    for kind in ("BADQPOS", "BADQVEL", "BADQACC"):
      if d.warning[getattr(mujoco.mjtWarning, f"mjWARN_{kind}")].number > 0:
        raise SimulationDiverged(
          f"t = {t:.2f} s: the simulation diverged (MuJoCo {kind}: a non-finite or huge "
          "state, reset by MuJoCo); check the policy's gains and the model"
        )
    if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
      raise SimulationDiverged(f"t = {t:.2f} s: the simulation state is not finite")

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
  folder = sim.folder if options.export else Path(".")
  log_path = Path(options.log_file) if options.log_file else folder / "sim2sim.json"
  viewer = None
  recording = None  # (VideoOut, renderer, camera), opened together
  every = 1
  try:
    viewer = _open_viewer(sim) if options.mode == "window" else None
    if options.video:
      recording = open_video(
        sim.model, sim.index.base_body, options.video, options.video_fps, options.video_size, log
      )
      every = max(1, round(1.0 / (options.video_fps * sim.dt)))
  except BaseException:
    sim.close()  # A teleop server would go on serving otherwise.
    if viewer is not None:
      viewer.close()
    raise
  records: list[dict] = []
  falls: list[dict] = []
  stopped = ""
  diverged: str | None = None
  max_steps = math.inf if options.duration_s == 0 else round(options.duration_s / sim.dt)
  log(
    f"sim2sim {sim.policy.task or '?'}: {sim.mjcf}, {options.commands} commands, "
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
      if recording is not None and (sim.steps - 1) % every == 0:
        video, renderer, camera = recording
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
  except SimulationDiverged as err:
    diverged = str(err)
    stopped = f"diverged at {diverged}"
  finally:
    wall = time.perf_counter() - start
    sim.close()
    if viewer is not None:
      viewer.close()
    if recording is not None:
      video, renderer, _ = recording
      video.close()
      renderer.close()
  sim_time = sim.steps * sim.dt
  summary = _summary(records, falls, sim_time, wall, stopped)
  summary["diverged"] = diverged
  if recording is not None:
    video = recording[0]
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
  if diverged is not None:
    raise SimulationDiverged(f"{sim.folder}: {diverged} (log {log_path})")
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
    # The same means under the catalogue's names and units (`cwi eval` scores them so too).
    "metrics": {"v_err": lin, "omega_err": yaw, "h_err_mm": 1000.0 * h_err},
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
