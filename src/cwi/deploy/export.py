"""`cwi export`: a checkpoint's policy as ONNX plus the metadata a deploy program needs.

`<name>.onnx` maps the actor's concatenated observation (N, obs_dim), raw as the env computes it,
to the mean action (N, num_actions); the observation normaliser is inside the graph. Next to it,
`<name>.json` says how to build that input and use the output: the observation terms in order
with their sizes and history lengths, the joints in action order with PD gains, nominal pose,
action scale and limits (q* = q0 + alpha * a), the control period, the command ranges, the robot
and the checkpoint's provenance. `<name>_scene/scene.xml` (plus its mesh assets) is the scene
mjlab simulated: robot with its PD actuators, armature and IMU sensors, ground plane, and the
solver options of training, so `cwi sim2sim` needs nothing but the export folder. The export is
checked against torch with onnxruntime on random observations before anything is written; every
file is written atomically.
"""

from __future__ import annotations

import io
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from cwi.deploy.policy_file import (
  FallLimits,
  HandFrame,
  ObservationLayout,
  ObservationTerm,
  OnnxFile,
  PolicyFile,
  PolicyJoint,
  SceneFile,
)
from cwi.files import write_file_atomic

ONNX_ATOL = 1e-5
ONNX_RTOL = 1e-4
"""onnxruntime's actions may differ from torch's by ONNX_ATOL + ONNX_RTOL x |torch's| per element:
float32 rounding in another kernel order (a trained student's 1014 -> 512 -> 256 -> 128 MLP on
actions of a few units came out 1.1e-5 apart); a wrong graph is off by far more."""


@dataclass
class ExportOptions:
  checkpoint: str
  task: str | None = None
  """The checkpoint's task; read from its run's summary.json when not given."""
  out: str | None = None
  """Output folder; default: next to the checkpoint."""
  name: str = "policy"
  dataset: str = ""
  """Only to build the env the observation layout is read from; "" uses the synthetic one."""


def export_policy(options: ExportOptions, log: Callable[[str], None] = print) -> dict:
  # Heavy imports inside: deploy programs import this module's constants without torch or mjlab.
  from tensordict import TensorDict

  from cwi.env.grouped import CwiRlEnv
  from cwi.robots import get_robot
  from cwi.runs import TrainedRun

  # Read (safely) and checked before any env is built.
  run = TrainedRun.open(options.checkpoint, options.task)
  checkpoint, task = run.checkpoint, run.require_task()
  robot = run.robot
  # The layout does not depend on the data; a dataset is needed to build the env at all. A
  # baseline's own observation layout (HOVER*'s masked command), as `cwi eval` builds it.
  cfg = run.env_cfg("play", num_envs=1, dataset=options.dataset)
  env = CwiRlEnv(cfg, device="cpu")
  try:
    obs = env.observation_manager.compute()
    layout = observation_layout(env, run.actor_group)
    step_dt = env.step_dt
    scene = scene_spec(env)
    policy_actions = env.action_manager.total_action_dim
  finally:
    env.close()
  if policy_actions != get_robot(robot).num_actions:
    # HOMIE*: the policy drives the legs only; its upper body is PD-held to the references,
    # which a deploy program would have to supply as joint targets: not a deployable student.
    raise ValueError(
      f"{checkpoint}: its method '{run.method}' acts on "
      f"{policy_actions} of the {get_robot(robot).num_actions} joints; cwi export writes "
      "whole-body policies (every joint in the action)"
    )
  obs_td = TensorDict(obs, batch_size=[1])
  actor = run.actor(obs_td, get_robot(robot).num_actions, "cpu")
  onnx_bytes = to_onnx(actor)
  max_error = check_onnx(onnx_bytes, actor, layout["size"])
  out = Path(options.out) if options.out else checkpoint.parent
  onnx_path, meta_path = out / f"{options.name}.onnx", out / f"{options.name}.json"
  scene_dir = f"{options.name}_scene"
  policy = policy_file(
    robot,
    task,
    layout,
    step_dt,
    checkpoint,
    max_error,
    OnnxFile(onnx_path.name),
    SceneFile(f"{scene_dir}/scene.xml"),
  )
  write_file_atomic(onnx_path, onnx_bytes)
  write_scene(scene, out / scene_dir, robot_asset_dirs(robot))
  policy.write(meta_path)
  log(f"exported {task} ({layout['size']} inputs -> {policy.num_actions} actions)")
  log(f"  {onnx_path}\n  {meta_path}\n  {out / scene_dir / 'scene.xml'}")
  log(f"  onnxruntime vs torch: max |diff| {max_error:.2e}")
  return policy.to_json()


def observation_layout(env, group: str) -> dict:
  """The actor group's terms in input order: name, size per frame, history length."""
  manager = env.observation_manager
  names = manager.active_terms[group]
  dims = manager.group_obs_term_dim[group]
  terms, offset = [], 0
  for name, dim in zip(names, dims, strict=True):
    size = math.prod(dim)
    term_cfg = manager.get_term_cfg(group, name)
    history = term_cfg.history_length or 1
    term = {
      "name": name,
      "offset": offset,
      "size": size,
      "history": history,
      "frame_size": size // history,
      "order": "oldest first" if history > 1 else "current",
    }
    if "sensor_name" in term_cfg.params:  # The MuJoCo sensor a deploy program reads it from.
      term["sensor"] = term_cfg.params["sensor_name"]
    terms.append(term)
    offset += size
  return {"group": group, "size": offset, "terms": terms}


SOLVER_OPTIONS = (
  "timestep", "integrator", "cone", "impratio", "gravity", "iterations", "tolerance",
  "ls_iterations", "ls_tolerance", "ccd_iterations", "jacobian", "solver", "disableflags",
  "enableflags",
)  # fmt: skip


def scene_spec(env):
  """A copy of the env's scene spec (one env) carrying the options mjlab applies only to the
  compiled model (timestep, solver iterations, integrator, ...), so the XML simulates alike."""
  spec = env.scene.spec.copy()
  opt = env.sim.mj_model.opt
  for name in SOLVER_OPTIONS:
    setattr(spec.option, name, getattr(opt, name))
  return spec


def robot_asset_dirs(robot: str) -> list[Path]:
  """Where the robot's MJCF finds its meshes: a spec loaded from a file keeps only the names."""
  from cwi.robots import get_robot

  spec = get_robot(robot).spec_fn()
  base = Path(spec.modelfiledir or ".")
  return [base / spec.meshdir, base / spec.texturedir, base]


def write_scene(spec, folder: Path, asset_dirs: Sequence[Path] = ()) -> None:
  """`folder/scene.xml` and its assets, replacing `folder` in one rename (a reader never sees a
  scene half written, or one whose meshes belong to another export). mjlab's `export_spec`
  writes the XML and the assets held in memory; files the robot's MJCF loaded from disk are
  copied from `asset_dirs`."""
  from mjlab.utils.spec import export_spec

  folder.parent.mkdir(parents=True, exist_ok=True)
  tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
  try:
    export_spec(spec, tmp)
    for name in _referenced_files(tmp / "scene.xml"):
      target = tmp / "assets" / name
      if target.exists():
        continue
      found = next((d / name for d in asset_dirs if (d / name).is_file()), None)
      if found is None:
        raise FileNotFoundError(f"scene asset '{name}' not found in {[str(d) for d in asset_dirs]}")
      target.parent.mkdir(parents=True, exist_ok=True)
      shutil.copyfile(found, target)
    tmp.chmod(0o755)
    if folder.exists():
      shutil.rmtree(folder)
    os.replace(tmp, folder)
  except BaseException:
    shutil.rmtree(tmp, ignore_errors=True)
    raise


def _referenced_files(xml: Path) -> list[str]:
  import xml.etree.ElementTree as ET

  return sorted({f for e in ET.parse(xml).getroot().iter() if (f := e.get("file"))})


def to_onnx(actor) -> bytes:
  """The actor (normaliser, MLP, mean of its distribution) as an ONNX graph, batch size 1."""
  import torch

  model = actor.as_onnx(verbose=False).to("cpu").eval()
  buffer = io.BytesIO()
  torch.onnx.export(
    model,
    model.get_dummy_inputs(),
    # torch types `f` as a path, but the TorchScript exporter (dynamo=False) writes to any file.
    buffer,  # pyright: ignore[reportArgumentType]
    export_params=True,
    opset_version=18,
    input_names=model.input_names,
    output_names=model.output_names,
    dynamic_axes={},
    dynamo=False,
  )
  return buffer.getvalue()


def onnx_matches(got, expected) -> bool:
  """Whether onnxruntime's actions `got` are torch's `expected` within ONNX_ATOL + ONNX_RTOL."""
  import numpy as np

  return bool(np.all(np.abs(got - expected) <= ONNX_ATOL + ONNX_RTOL * np.abs(expected)))


def check_onnx(onnx_bytes: bytes, actor, obs_size: int, samples: int = 16) -> float:
  """Largest |onnxruntime - torch| over random observations; raises where `onnx_matches` fails."""
  import numpy as np
  import onnxruntime as ort
  import torch

  session = ort.InferenceSession(onnx_bytes, providers=["CPUExecutionProvider"])
  model = actor.as_onnx(verbose=False).to("cpu").eval()
  generator = torch.Generator().manual_seed(0)
  worst, matches = 0.0, True
  for _ in range(samples):
    x = torch.randn(1, obs_size, generator=generator)
    with torch.inference_mode():
      expected = model(x).numpy()
    got = session.run(None, {"obs": x.numpy()})[0]
    worst = max(worst, float(np.abs(got - expected).max()))
    matches = matches and onnx_matches(got, expected)
  if not matches:
    raise ValueError(
      f"ONNX export differs from torch by up to {worst:.2e} (allowed: {ONNX_ATOL} + "
      f"{ONNX_RTOL} x |action| per element)"
    )
  return worst


def policy_file(
  robot: str,
  task: str,
  layout: dict,
  step_dt: float,
  checkpoint: Path,
  max_error: float,
  onnx: OnnxFile,
  scene: SceneFile,
) -> PolicyFile:
  """The export's policy.json: the robot's joints, ranges and hand frames, training's fall limits
  and sensor noise, the observation layout, and the checkpoint's provenance."""
  from cwi.deploy.teleop.mapping import teleop_geometry
  from cwi.env.randomization import PROPRIO_NOISE
  from cwi.evaluation.protocol import provenance
  from cwi.robots import get_robot
  from cwi.tasks.env_cfg import FALL_HEIGHT_MARGIN_M, FALL_ORIENTATION_RAD

  spec = get_robot(robot)
  policy = PolicyFile(
    robot=robot,
    task=task,
    observation=ObservationLayout(
      group=layout["group"],
      size=layout["size"],
      terms=tuple(ObservationTerm(**t) for t in layout["terms"]),
    ),
    joints=tuple(
      PolicyJoint(
        name=j.name,
        group=j.group,
        kp=j.stiffness,
        kd=j.damping,
        q0=j.nominal,
        action_scale=j.action_scale,
        lower=j.lower,
        upper=j.upper,
        effort_limit=j.effort_limit,
        velocity_limit=j.velocity_limit,
        armature=j.armature,
      )
      for j in spec.joints
    ),
    physics_dt_s=spec.physics_dt,
    decimation=spec.decimation,
    command_ranges={k: (lo, hi) for k, (lo, hi) in spec.command_ranges.as_dict().items()},
    onnx=onnx,
    # Training's fall termination (cwi.tasks.env_cfg), which sim2sim stops on.
    fall=FallLimits(spec.feasible_base_height[0] - FALL_HEIGHT_MARGIN_M, FALL_ORIENTATION_RAD),
    base_body=spec.base_body,
    initial_base_height_m=spec.standing_base_height,
    hand_frames=tuple(
      HandFrame(f.side, f.site, f.body, tuple((x, y, z) for x, y, z in f.keypoint_offsets))
      for f in spec.hand_frames
    ),
    sensor_noise=dict(PROPRIO_NOISE),
    scene=scene,
    teleop=teleop_geometry(spec),
    checkpoint=provenance(checkpoint),
    onnx_check_max_abs_error=max_error,
  )
  if not math.isclose(policy.control_period_s, step_dt, rel_tol=1e-6):
    raise ValueError(f"{task}: env step {step_dt} s != physics_dt x decimation of {robot}")
  # What is written is what a deploy program reads back: validated by the same schema.
  return PolicyFile.from_json(policy.to_json(), source=f"{task} export")
