"""`cwi sim2sim` and its observation code (`cwi.deploy.observation`) against training.

The equivalence tests run a real student (one RL iteration on the synthetic dataset, exported)
in the mjlab env and rebuild, from the env's state copied into the exported plain-MuJoCo scene at
every step, the observation and the physics; the rest checks the command script, the latency
FIFOs, a headless run's log, video frames and the errors on bad input.
"""

from __future__ import annotations

import json
import re
import shutil
import time
from pathlib import Path

import mujoco
import numpy as np
import onnxruntime as ort
import pytest
import torch

from cwi.deploy.commands import DeployCommand
from cwi.deploy.observation import Fifo, Observation, SensorNoise
from cwi.deploy.scene import load_scene
from cwi.deploy.sim2sim import (
  Sim2sim,
  Sim2simOptions,
  SimulationDiverged,
  load_export,
  run_sim2sim,
)
from cwi.deploy.sources import ScriptLimits, ScriptSource
from cwi.deploy.video import make_renderer
from tests.helpers import small_run

OBS_ATOL = 1e-5
"""The env computes in float32 (Warp), the port in float64 from the env's float32 state; the
derived quantities (gyro, base orientation) differ by float32 rounding, ~1e-6 at most."""
QPOS_ATOL, QVEL_ATOL = 1e-4, 1e-2
"""Warp (float32) and C MuJoCo (float64) both step the same model with the same 10 solver
iterations; over 10 policy steps (40 physics steps) they drift ~1e-6 rad / 1e-5 rad/s apart."""


@pytest.fixture(scope="module")
def student_export(tmp_path_factory, oli_dataset) -> Path:
  """A one-iteration RL-only student (no teacher needed), exported with its scene."""
  from cwi.deploy.export import ExportOptions, export_policy
  from cwi.scripts.train import run_training

  root = tmp_path_factory.mktemp("student")
  run = run_training(
    small_run(root / "logs", oli_dataset, stage="student", distillation="rl"), log=lambda _: None
  )
  out = root / "export"
  export_policy(
    ExportOptions(checkpoint=str(run.checkpoint), out=str(out), dataset=str(oli_dataset)),
    log=lambda _: None,
  )
  return out


@pytest.fixture(scope="module")
def student_env(oli_dataset):
  """The student task's play env (no randomisation), one env on the CPU."""
  from cwi.env.grouped import CwiRlEnv
  from cwi.tasks.env_cfg import make_env_cfg

  cfg = make_env_cfg("oli", "student", dataset=oli_dataset, num_envs=1, play=True)
  env = CwiRlEnv(cfg, device="cpu")
  yield env
  env.close()


def _copy_state(env, data: mujoco.MjData) -> None:
  data.qpos[:] = env.sim.data.qpos[0].numpy()
  data.qvel[:] = env.sim.data.qvel[0].numpy()


def _env_command(env) -> DeployCommand:
  from cwi.env.commands import HEAD_COMMAND, LOCO_COMMAND, UPPER_COMMAND

  cm = env.command_manager
  return DeployCommand(
    loco=cm.get_command(LOCO_COMMAND)[0].numpy(),
    head=cm.get_command(HEAD_COMMAND)[0].numpy(),
    hand_keypoints=cm.get_term(UPPER_COMMAND).hand_keypoints[0].numpy(),
  )


def _same_layout(env, model: mujoco.MjModel) -> None:
  ref = env.sim.mj_model
  assert (model.nq, model.nv) == (ref.nq, ref.nv)
  assert [model.joint(i).name for i in range(model.njnt)] == [
    ref.joint(i).name for i in range(ref.njnt)
  ]


def test_observation_matches_training_step_by_step(student_export, student_env) -> None:
  folder, meta = load_export(student_export)
  model, _ = load_scene(folder, meta)
  _same_layout(student_env, model)
  data = mujoco.MjData(model)
  port = Observation(meta, model)
  session = ort.InferenceSession(str(folder / "policy.onnx"), providers=["CPUExecutionProvider"])
  env = student_env
  obs, _ = env.reset(seed=0)
  compared = 0
  for step in range(20):
    _copy_state(env, data)
    mujoco.mj_forward(model, data)
    last_action = env.action_manager.action[0].numpy()
    mine = port(data, _env_command(env), last_action)
    theirs = obs["student"][0].numpy()
    assert mine.shape == theirs.shape == (meta.observation.size,)
    for name, value in port.split(mine).items():
      expected = port.split(theirs)[name]
      err = np.abs(value - expected).max()
      assert err < OBS_ATOL, f"step {step}, term {name}: max |diff| {err:.2e}"
    actions = session.run(None, {"obs": theirs[None]})[0]
    assert np.abs(session.run(None, {"obs": mine[None]})[0] - actions).max() < 1e-4
    obs, *_ = env.step(torch.from_numpy(actions))
    compared += 1
    if int(env.episode_length_buf[0]) == 0:  # Auto-reset: the env's history starts again.
      port.reset()
  assert compared == 20


def test_pd_and_physics_match_mjlab(student_export, student_env) -> None:
  folder, meta = load_export(student_export)
  model, _ = load_scene(folder, meta)
  data = mujoco.MjData(model)
  env = student_env
  env.reset(seed=1)
  _copy_state(env, data)
  mujoco.mj_forward(model, data)
  q0 = np.array([j.q0 for j in meta.joints])
  scale = np.array([j.action_scale for j in meta.joints])
  effort = np.array([j.effort_limit for j in meta.joints])
  ref = env.sim.mj_model
  env_act = [ref.actuator(f"robot/{j.name}").id for j in meta.joints]
  rng = np.random.default_rng(0)
  saturated = False
  for step in range(10):
    # Step 3 asks for far-off targets, so that the force limits clip (as mjlab's do).
    a = rng.normal(0.0, 5.0 if step == 3 else 0.5, size=len(q0))
    env.step(torch.from_numpy(a[None]).float())
    assert int(env.episode_length_buf[0]) == step + 1, "the env reset; the comparison is over"
    data.ctrl[:] = q0 + scale * a
    for _ in range(meta.decimation):
      mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)  # mjlab's step ends with forward(): forces at the new state.
    np.testing.assert_allclose(data.ctrl, env.sim.data.ctrl[0].numpy()[env_act], atol=1e-5)
    force = env.sim.data.actuator_force[0].numpy()[env_act]
    np.testing.assert_allclose(data.actuator_force, force, atol=1e-2 * effort.max())
    saturated |= bool(np.any(np.isclose(np.abs(force), effort, rtol=1e-5)))
    np.testing.assert_allclose(data.qpos, env.sim.data.qpos[0].numpy(), atol=QPOS_ATOL)
    np.testing.assert_allclose(data.qvel, env.sim.data.qvel[0].numpy(), atol=QVEL_ATOL)
  assert saturated, "no actuator reached its force limit: the clipping was not exercised"


class EnvCommands:
  """The env's current commands as a `CommandSource`."""

  def __init__(self, env) -> None:
    self.env = env

  def command(self, t: float) -> DeployCommand:
    return _env_command(self.env)

  def close(self) -> None:
    pass


def test_sim2sim_loop_follows_mjlab_closed_loop(student_export, student_env) -> None:
  """Sim2sim's own loop (forward, observe, act, step) and the env, each on its own state and
  with the same policy, from the same start: they stay together."""
  env = student_env
  obs, _ = env.reset(seed=2)
  sim = Sim2sim(Sim2simOptions(export=str(student_export)))
  sim.source = EnvCommands(env)
  _copy_state(env, sim.data)
  session = sim.session
  for step in range(10):
    sim.step()
    actions = session.run(None, {"obs": obs["student"][0].numpy()[None]})[0]
    np.testing.assert_allclose(sim.last_action, actions[0], atol=1e-3, err_msg=f"step {step}")
    obs, *_ = env.step(torch.from_numpy(actions))
    assert int(env.episode_length_buf[0]) == step + 1, "the env reset; the comparison is over"
    np.testing.assert_allclose(sim.data.qpos, env.sim.data.qpos[0].numpy(), atol=QPOS_ATOL)
  sim.close()


def test_noise_widths_travel_in_the_export(student_export) -> None:
  """Training's sensor noise widths are written into policy.json and used from there."""
  from cwi.env.randomization import PROPRIO_NOISE as TRAINING

  _, policy = load_export(student_export)
  assert policy.sensor_noise == TRAINING
  sim = Sim2sim(Sim2simOptions(export=str(student_export), noise="uniform"))
  assert sim.observation.noise.widths == TRAINING
  sim.close()


# Commands.


def _nominal() -> DeployCommand:
  return DeployCommand(
    loco=[0.0, 0.0, 0.0, 0.8], head=[0.0, 0.0], hand_keypoints=np.arange(18) * 0.01
  )


def test_script_source_interpolates_and_holds(tmp_path) -> None:
  script = tmp_path / "walk.yaml"
  script.write_text(
    "- {t: 0.0}\n"
    "- {t: 1.0, v_x: 0.5, neck: 0.2}\n"
    "- {t: 3.0, v_x: 0.5, yaw_rate: 1.0, height: 0.6, hands: [" + ", ".join(["0.1"] * 18) + "]}\n"
    "- {t: 4.0, hands: nominal}\n"
  )
  source = ScriptSource(script, _nominal())
  c = source.command(-1.0)
  np.testing.assert_allclose(c.loco, [0.0, 0.0, 0.0, 0.8])
  c = source.command(0.5)
  np.testing.assert_allclose(c.loco, [0.25, 0.0, 0.0, 0.8])
  np.testing.assert_allclose(c.head, [0.1, 0.1])
  c = source.command(2.0)
  np.testing.assert_allclose(c.loco, [0.5, 0.0, 0.5, 0.7])
  np.testing.assert_allclose(c.hand_keypoints, 0.5 * (0.1 + np.arange(18) * 0.01))
  c = source.command(10.0)
  np.testing.assert_allclose(c.loco, [0.5, 0.0, 1.0, 0.6])
  np.testing.assert_allclose(c.hand_keypoints, np.arange(18) * 0.01)
  json_script = tmp_path / "stand.json"
  json_script.write_text(json.dumps({"keyframes": [{"t": 0, "v_y": 0.1}]}))
  np.testing.assert_allclose(ScriptSource(json_script, _nominal()).command(5).loco[1], 0.1)


@pytest.mark.parametrize(
  ("text", "message"),
  [
    ("- {t: 0}\n- {t: 1, speed: 1}\n", "entry 1: unknown field 'speed'"),
    ("- {v_x: 1}\n", "entry 0: field 't' is missing"),
    ("- {t: 1}\n- {t: 0.5}\n", "entry 1: field 't' must be >= 0"),
    ("- {t: 0, hands: [1, 2]}\n", "entry 0: field 'hands': expected 18 numbers"),
    ("- {t: 0, v_x: fast}\n", "entry 0: field 'v_x': expected a finite number"),
    ("- {t: 0, neck: [0.1]}\n", "entry 0: field 'neck': expected 2 numbers"),
    ("- 3\n", "entry 0: expected a mapping"),
    ("t: 0\n", "expected a list of keyframes"),
    ("[]\n", "no keyframes"),
    ("- {t: 0\n", "cannot parse it"),
  ],
)
def test_script_errors_name_file_entry_and_field(tmp_path, text, message) -> None:
  script = tmp_path / "bad.yaml"
  script.write_text(text)
  with pytest.raises(ValueError, match=re.escape(message)) as err:
    ScriptSource(script, _nominal())
  assert str(script) in str(err.value)


def test_script_values_outside_the_policy_s_command_ranges_are_refused(tmp_path) -> None:
  script = tmp_path / "fast.yaml"
  script.write_text("- {t: 0}\n- {t: 1, v_x: 3.0}\n")
  ranges = {"lin_vel_x": [-0.5, 1.0], "lin_vel_y": [-0.3, 0.3]}
  message = "entry 1: field 'v_x' = 3.0 is outside the policy's command range [-0.5, 1.0]"
  with pytest.raises(ValueError, match=re.escape(message)):
    ScriptSource(script, _nominal(), ScriptLimits(loco=ranges))
  assert ScriptSource(script, _nominal()).command(2.0).loco[0] == 3.0  # no ranges: as written


def test_missing_script_is_named(tmp_path) -> None:
  with pytest.raises(FileNotFoundError, match=r"nope\.yaml"):
    ScriptSource(tmp_path / "nope.yaml", _nominal())


# Latency and noise.


def test_fifo_delays_by_lag_and_backfills() -> None:
  assert [Fifo(0).push(x) for x in range(3)] == [0, 1, 2]
  fifo = Fifo(2)
  assert [fifo.push(x) for x in (5, 6, 7, 8)] == [5, 5, 5, 6]
  fifo.reset()
  assert fifo.push(9) == 9
  with pytest.raises(ValueError, match="latency"):
    Fifo(-1)


def _states(model: mujoco.MjModel, n: int):
  """n different states of the robot (random joint angles and velocities)."""
  rng = np.random.default_rng(3)
  data = mujoco.MjData(model)
  for _ in range(n):
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.qpos[7:] += rng.normal(0.0, 0.1, size=model.nq - 7)
    data.qvel[:] = rng.normal(0.0, 0.5, size=model.nv)
    mujoco.mj_forward(model, data)
    yield data


def test_observation_latency_and_noise(student_export) -> None:
  folder, meta = load_export(student_export)
  model, _ = load_scene(folder, meta)
  command = _nominal()
  plain, late = Observation(meta, model), Observation(meta, model, latency_steps=2)
  frames, late_frames = [], []
  for k, data in enumerate(_states(model, 6)):
    action = np.full(meta.num_actions, float(k))
    frames.append(plain.frame(data, command, action))
    late_frames.append(late.frame(data, command, action))
  for k in range(6):
    for name in ("base_ang_vel", "projected_gravity", "joint_pos", "joint_vel"):
      np.testing.assert_array_equal(late_frames[k][name], frames[max(0, k - 2)][name])
    np.testing.assert_array_equal(late_frames[k]["last_action"], frames[k]["last_action"])

  def noisy(seed: int) -> list[np.ndarray]:
    obs = Observation(meta, model, noise=SensorNoise("uniform", 1.0), seed=seed)
    return [obs(d, command, np.zeros(meta.num_actions)) for d in _states(model, 3)]

  clean = Observation(meta, model)(next(_states(model, 1)), command, np.zeros(31))
  a, b, c = noisy(0), noisy(0), noisy(1)
  np.testing.assert_array_equal(a[2], b[2])
  assert not np.array_equal(a[2], c[2])
  diff = plain.split(a[0] - clean)
  assert 0 < np.abs(diff["joint_vel"]).max() <= meta.sensor_noise["joint_vel"] + 1e-6
  assert np.abs(diff["last_action"]).max() == 0 and np.abs(diff["loco_command"]).max() == 0


def test_action_latency_holds_the_targets(student_export) -> None:
  sim = Sim2sim(Sim2simOptions(export=str(student_export), action_latency_steps=1))
  q0, scale = sim.q0, sim.scale
  sim.step()
  np.testing.assert_allclose(sim.data.ctrl, q0)  # The FIFO starts full of action 0.
  first = sim.last_action.copy()
  sim.step()
  np.testing.assert_allclose(sim.data.ctrl, q0 + scale * first)
  sim.close()


def test_teleop_source_holds_until_a_headset_connects(student_export) -> None:
  pytest.importorskip("websockets")
  sim = Sim2sim(Sim2simOptions(export=str(student_export), commands="teleop", teleop_port=0))
  try:
    info = sim.step()
    assert info.command.hold and info.command.loco[:3].tolist() == [0.0, 0.0, 0.0]
    assert sim.source.url.startswith("http://")
  finally:
    sim.close()


# Runs.


def test_headless_run_writes_its_log(student_export, tmp_path) -> None:
  script = tmp_path / "walk.yaml"
  script.write_text("- {t: 0}\n- {t: 1, v_x: 0.3}\n")
  log_file = tmp_path / "run.json"
  lines: list[str] = []
  summary = run_sim2sim(
    Sim2simOptions(
      export=str(student_export),
      commands=str(script),
      duration_s=2.0,
      continue_after_fall=True,
      obs_latency_steps=1,
      noise="gaussian",
      log_file=str(log_file),
    ),
    log=lines.append,
  )
  log = json.loads(log_file.read_text())
  assert log["format"] == "cwi.sim2sim_log" and log["summary"] == json.loads(json.dumps(summary))
  assert summary["policy_steps"] == 100 and summary["duration_s"] == pytest.approx(2.0)
  assert summary["real_time_factor"] > 0 and np.isfinite(summary["lin_vel_error_mean"])
  # The catalogue's names and units (cwi.metric_catalogue), as cwi eval reports them.
  assert summary["metrics"] == {
    "v_err": summary["lin_vel_error_mean"],
    "omega_err": summary["yaw_rate_error_mean"],
    "h_err_mm": pytest.approx(1000 * summary["height_error_mean"]),
  }
  steps = log["steps"]
  assert steps[-1]["command"][0] == pytest.approx(0.3) and steps[25]["command"][0] == pytest.approx(
    0.15
  )
  assert all(s["base_height"] > 0 for s in steps)
  assert sum(line.startswith("t ") for line in lines) == 2  # One status line per sim second.
  assert lines[-1].startswith("done: 2.00 s simulated")


def test_stops_on_fall_with_a_message(student_export, tmp_path) -> None:
  lines: list[str] = []
  summary = run_sim2sim(
    Sim2simOptions(
      export=str(student_export),
      duration_s=1.0,
      fall_min_height_m=5.0,
      log_file=str(tmp_path / "fall.json"),
    ),
    log=lines.append,
  )
  assert summary["policy_steps"] == 1 and len(summary["falls"]) == 1
  assert "fell at t = 0.00 s (base height" in summary["stopped"]
  assert any("--continue-after-fall" in line for line in lines)


def test_user_mjcf_runs_with_trainings_actuators(student_export, tmp_path) -> None:
  """The robot's own MJCF (no actuators, no floor, names without mjlab's prefix)."""
  mjcf = Path(__file__).parents[2] / "src/cwi/robots/oli/oli.xml"
  sim = Sim2sim(Sim2simOptions(export=str(student_export), mjcf=str(mjcf)))
  folder, meta = load_export(student_export)
  exported, _ = load_scene(folder, meta)
  assert sim.model.nu == exported.nu == meta.num_actions
  np.testing.assert_array_equal(sim.model.actuator_gainprm, exported.actuator_gainprm)
  np.testing.assert_array_equal(sim.model.actuator_forcerange, exported.actuator_forcerange)
  assert sim.model.opt.iterations == exported.opt.iterations
  for _ in range(5):
    info = sim.step()
  assert info.base_height > 0.5  # Standing on the added ground plane.
  sim.close()


def test_video_frames(student_export, tmp_path) -> None:
  folder, meta = load_export(student_export)
  model, _ = load_scene(folder, meta)
  try:
    make_renderer(model, 64, 48).close()
  except RuntimeError as err:
    pytest.skip(f"no offscreen OpenGL here: {err}")
  frames = tmp_path / "frames"
  summary = run_sim2sim(
    Sim2simOptions(
      export=str(student_export),
      duration_s=0.2,
      continue_after_fall=True,
      video=str(frames),
      video_size=(160, 120),
      log_file=str(tmp_path / "video.json"),
    ),
    log=lambda _: None,
  )
  pngs = sorted(frames.glob("frame_*.png"))
  assert summary["video"]["frames"] == len(pngs) == 5
  assert pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  pytest.importorskip("imageio_ffmpeg", reason="MP4 needs imageio-ffmpeg (PNG frames checked)")
  mp4 = tmp_path / "run.mp4"
  options = Sim2simOptions(
    export=str(student_export), duration_s=0.1, video=str(mp4), video_size=(160, 120)
  )
  summary = run_sim2sim(options, log=lambda _: None)
  assert summary["video"] == {"path": str(mp4), "frames": 3}
  assert mp4.read_bytes()[4:8] == b"ftyp"


# Bad input.


def test_bad_export_is_named(student_export, tmp_path) -> None:
  with pytest.raises(FileNotFoundError, match="does not exist"):
    load_export(tmp_path / "missing")
  empty = tmp_path / "empty"
  empty.mkdir()
  with pytest.raises(FileNotFoundError, match=re.escape(str(empty / "policy.json"))):
    load_export(empty)
  broken = tmp_path / "broken"
  broken.mkdir()
  (broken / "policy.json").write_text("{")
  with pytest.raises(ValueError, match="not valid JSON"):
    load_export(broken)
  old = tmp_path / "old"
  shutil.copytree(student_export, old)
  meta = json.loads((old / "policy.json").read_text())
  (old / "policy.json").write_text(json.dumps({**meta, "version": 99}))
  with pytest.raises(ValueError, match=r"policy.json: field 'version' is 99"):
    load_export(old)
  del meta["joints"][3]["kp"]
  (old / "policy.json").write_text(json.dumps(meta))
  with pytest.raises(ValueError, match=re.escape("field 'joints[3].kp' is missing")):
    load_export(old)


def _edited_export(student_export: Path, tmp_path: Path, edit) -> Path:
  folder = tmp_path / "edited"
  shutil.copytree(student_export, folder)
  meta = json.loads((folder / "policy.json").read_text())
  edit(meta)
  (folder / "policy.json").write_text(json.dumps(meta))
  return folder


@pytest.mark.parametrize(
  "edit, message",
  [
    (lambda m: m["joints"][0].update(kp=float("nan")), "field 'joints[0].kp': expected a finite"),
    (lambda m: m.update(decimation=0), "field 'decimation': expected an integer in [1, 1000]"),
    (lambda m: m.update(joints=5), "field 'joints': expected a list"),
    (lambda m: m.update(onnx="policy.onnx"), "field 'onnx': expected an object"),
    (lambda m: m["joints"].pop(), "field 'num_actions' is 31 but 'joints' lists 30"),
    (lambda m: m["observation"].update(size=3), "field 'observation.size' is 3"),
    (lambda m: m["command_ranges"].pop("base_height"), "field 'command_ranges.base_height'"),
    (lambda m: m["fall"].update(max_tilt_rad="steep"), "field 'fall.max_tilt_rad': expected"),
    (lambda m: m["sensor_noise"].update(joint_vel=-1), "field 'sensor_noise.joint_vel'"),
  ],
)
def test_policy_json_is_validated_before_anything_runs(student_export, tmp_path, edit, message):
  """The issue's bad policy.json files: each is refused by the schema with the file and field
  named, before a model is built (a NaN gain used to run and report "0 falls")."""
  from cwi.cli import main

  folder = _edited_export(student_export, tmp_path, edit)
  with pytest.raises(ValueError, match=re.escape(message)) as err:
    Sim2sim(Sim2simOptions(export=str(folder)))
  assert str(folder / "policy.json") in str(err.value)
  assert main(["sim2sim", "--export", str(folder), "--duration-s", "0.1"]) == 2


def test_truncated_onnx_is_named(student_export, tmp_path, capsys) -> None:
  from cwi.cli import main

  folder = _edited_export(student_export, tmp_path, lambda m: None)
  onnx = folder / "policy.onnx"
  onnx.write_bytes(onnx.read_bytes()[:1000])
  with pytest.raises(ValueError, match=re.escape(f"{onnx}: onnxruntime cannot run it")):
    Sim2sim(Sim2simOptions(export=str(folder)))
  assert main(["sim2sim", "--export", str(folder), "--duration-s", "0.1"]) == 2
  assert "Traceback" not in capsys.readouterr().err


def test_a_diverged_simulation_fails(student_export, tmp_path, capsys) -> None:
  """A non-finite state is a failure (exit 1), not a run with "0 falls": MuJoCo resets a blown-up
  state to qpos0 and warns, and that reset is caught too."""
  from cwi.cli import main

  sim = Sim2sim(Sim2simOptions(export=str(student_export)))
  sim.step()
  sim.data.qvel[:] = np.nan
  with pytest.raises(SimulationDiverged, match="non-finite"):
    sim.step()
  sim.close()
  # End to end: gains that make the physics explode.
  stiff = _edited_export(
    student_export,
    tmp_path,
    lambda m: [j.update(kp=1e6, kd=0.0, armature=0.0) for j in m["joints"]],
  )
  log_file = tmp_path / "diverged.json"
  args = ["sim2sim", "--export", str(stiff), "--duration-s", "2", "--log-file", str(log_file)]
  assert main([*args, "--continue-after-fall"]) == 1
  err = capsys.readouterr().err
  assert "diverged" in err and "Traceback" not in err
  assert json.loads(log_file.read_text())["summary"]["diverged"]


def test_script_neck_and_hands_are_checked_against_their_ranges(student_export, tmp_path):
  _, policy = load_export(student_export)
  limits = ScriptLimits.of(policy)
  (lo, hi), _ = limits.neck
  script = tmp_path / "neck.yaml"
  script.write_text(f"- {{t: 0, neck: [{hi + 0.5}, 0.0]}}\n")
  with pytest.raises(ValueError, match=re.escape("entry 0: field 'neck'[0] =")):
    ScriptSource(script, _nominal(), limits)
  far = [5.0] * 18
  script.write_text(f"- {{t: 0, hands: {far}}}\n")
  with pytest.raises(ValueError, match=r"field 'hands': a left-hand keypoint is .* beyond"):
    ScriptSource(script, _nominal(), limits)
  sim = Sim2sim(Sim2simOptions(export=str(student_export)))
  nominal = sim.nominal
  sim.close()
  script.write_text(f"- {{t: 0, neck: [{lo}, 0.0], hands: nominal}}\n")
  ScriptSource(script, nominal, limits)  # In range: accepted.


def test_mjcf_without_a_joint_is_named(student_export, tmp_path) -> None:
  source = (Path(__file__).parents[2] / "src/cwi/robots/oli/oli.xml").read_text()
  mjcf = tmp_path / "robot.xml"
  mjcf.write_text(source.replace('name="left_knee_joint"', 'name="left_knee"'))
  with pytest.raises(ValueError, match=r"robot.xml: the model has no joint 'left_knee_joint'"):
    Sim2sim(Sim2simOptions(export=str(student_export), mjcf=str(mjcf)))
  with pytest.raises(FileNotFoundError, match=r"nothing\.xml"):
    Sim2sim(Sim2simOptions(export=str(student_export), mjcf=str(tmp_path / "nothing.xml")))


def test_sim2sim_runs_without_torch_mjlab_or_warp(student_export, tmp_path) -> None:
  """A deploy machine needs numpy, mujoco and onnxruntime only: with torch, mjlab and warp made
  unimportable, the exported policy still runs."""
  import subprocess
  import sys

  log = tmp_path / "log.json"
  script = (
    "import sys\n"
    "for m in ('torch', 'mjlab', 'warp'): sys.modules[m] = None\n"
    "from cwi.deploy.sim2sim import Sim2simOptions, run_sim2sim\n"
    f"out = run_sim2sim(Sim2simOptions(export={str(student_export)!r}, duration_s=0.5, "
    f"quiet=True, log_file={str(log)!r}), log=lambda _: None)\n"
    "print('ok', len(out['falls']))\n"
  )
  done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
  assert done.returncode == 0, done.stderr
  assert done.stdout.strip().startswith("ok") and log.is_file()


def test_the_teleop_page_drives_the_simulated_robot(student_export, tmp_path) -> None:
  """Browser -> WebSocket -> teleop server -> sim2sim's policy input: the page's scripted input
  (headless Chromium, `?test=1`) reaches the ONNX policy's loco_command and hand_keypoints
  inputs, and the robot holds before the page connects."""
  from tests.deploy.test_teleop_browser import CHROMIUM, START_TIMEOUT_S, chromium

  if not CHROMIUM.exists():
    pytest.skip(f"needs Chromium at {CHROMIUM}")
  sim = Sim2sim(Sim2simOptions(export=str(student_export), commands="teleop", teleop_port=0))
  terms = {t.name: t for t in sim.policy.observation.terms}
  inputs = []
  build = sim.observation

  def recording(*args, **kwargs):
    obs = build(*args, **kwargs)
    inputs.append(obs.copy())
    return obs

  sim.observation = recording
  try:
    first = sim.step()
    assert first.command.hold
    followed = []
    with chromium(f"{sim.source.url}?test=1", tmp_path / "profile"):
      start = time.monotonic()
      while time.monotonic() - start < START_TIMEOUT_S:
        info = sim.step()
        if not info.command.hold:
          followed.append((info.command, inputs[-1]))
          if info.command.loco[0] > 0.5:
            break
        time.sleep(0.02)  # about the real-time pace of the page's script
  finally:
    sim.close()
  assert followed and followed[-1][0].loco[0] > 0.5, "the page's v_x ramp never reached the sim"
  loco, hands = terms["loco_command"], terms["hand_keypoints"]
  for command, obs in followed:
    np.testing.assert_allclose(obs[loco.offset : loco.offset + 4], command.loco, atol=1e-6)
    got = obs[hands.offset : hands.offset + 18]
    np.testing.assert_allclose(got, command.hand_keypoints, atol=1e-6)


@pytest.fixture
def as_shipped(student_export, tmp_path, monkeypatch) -> Path:
  """`student_export` standing in for the shipped Oli policy (`cwi.examples.SHIPPED_POLICIES`)."""
  shipped = tmp_path / "policies"
  # Without the logs other tests' runs left in the export folder.
  shutil.copytree(student_export, shipped / "oli", ignore=shutil.ignore_patterns("sim2sim*.json"))
  monkeypatch.setattr("cwi.examples.SHIPPED_POLICIES", shipped)
  return shipped / "oli"


def test_without_an_export_sim2sim_runs_the_shipped_policy(as_shipped, tmp_path, monkeypatch):
  from cwi.examples import MIXED_SCRIPT

  monkeypatch.chdir(tmp_path)
  summary = run_sim2sim(
    Sim2simOptions(commands=str(MIXED_SCRIPT), duration_s=1.0, continue_after_fall=True),
    log=lambda _: None,
  )
  log = json.loads((tmp_path / "sim2sim.json").read_text())  # Not into the package's folder.
  assert log["export"] == str(as_shipped) and summary["policy_steps"] == 50
  assert not (as_shipped / "sim2sim.json").exists()


def test_no_shipped_policy_is_named(tmp_path, monkeypatch) -> None:
  from cwi.examples import shipped_policy

  monkeypatch.setattr("cwi.examples.SHIPPED_POLICIES", tmp_path)
  with pytest.raises(FileNotFoundError, match="no shipped policy for robot 'g1'"):
    shipped_policy("g1")
  with pytest.raises(FileNotFoundError, match="no shipped policy"):
    Sim2sim(Sim2simOptions())


def test_the_mixed_script_is_within_the_oli_policy_s_ranges(student_export) -> None:
  """Every keyframe of the 60 s script passes the checks a script gets against an Oli export."""
  from cwi.examples import MIXED_SCRIPT

  _, policy = load_export(str(student_export), "policy")
  sim = Sim2sim(Sim2simOptions(export=str(student_export)))
  source = ScriptSource(MIXED_SCRIPT, sim.nominal, ScriptLimits.of(policy))
  walk, squat, side = source.command(19.0), source.command(38.0), source.command(52.0)
  assert walk.loco[0] == pytest.approx(0.5) and squat.loco[3] == pytest.approx(0.72)
  assert side.loco[1] == pytest.approx(0.3) and source.command(60.0).loco == pytest.approx(
    [0, 0, 0, 0.88]
  )


def test_demo_drives_the_shipped_policy_through_the_mixed_script(as_shipped, tmp_path) -> None:
  from cwi.demo import DemoOptions, format_report, run_shipped_policy

  lines: list[str] = []
  summary = run_shipped_policy(DemoOptions(video=False), tmp_path, lines.append)
  assert (
    summary is not None
    and summary["duration_s"] == pytest.approx(60.0)
    and summary["export"] == str(as_shipped)
  )
  assert (tmp_path / "shipped_policy_sim2sim.json").is_file()
  assert any(line.strip().startswith("shipped policy over 60 s: falls") for line in lines)
  report = {"robot": "oli", "seconds": 1.0, "teacher_checkpoint": "t", "student_checkpoint": "s"}
  text = format_report({**report, "shipped_policy": summary, "evaluation": _EMPTY_EVAL})
  assert "falls" in text and "v_err" in text and "h_err" in text and " mm" in text
  skipped: list[str] = []
  assert run_shipped_policy(DemoOptions(robot="g1"), tmp_path, skipped.append) is None
  assert "skipped" in skipped[0] and "'g1'" in skipped[0]


_EMPTY_EVAL = {"task": "Cwi-Student-Oli", "checkpoint": {"path": "s"}, "metrics": {}}


def test_teleop_reads_the_shipped_policy_by_default(as_shipped, monkeypatch) -> None:
  from cwi.deploy.teleop import app

  read: list[dict] = []
  monkeypatch.setattr(app.TeleopConfig, "from_metadata", lambda meta: read.append(meta) or "cfg")
  assert app.load_config(app.TeleopOptions()) == "cfg"
  assert read == [json.loads((as_shipped / "policy.json").read_text())]
