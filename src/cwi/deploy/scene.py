"""The scene `cwi sim2sim` simulates: the exported MJCF (or a user's own robot model) with the
policy's PD actuators, armature and training's solver options, in plain MuJoCo."""

from __future__ import annotations

import math
from pathlib import Path

from cwi.deploy.policy_file import PolicyFile, PolicyJoint


def load_scene(folder: Path, policy: PolicyFile, mjcf: str | Path | None = None):
  """(MjModel, path) of the scene to simulate: the exported one, or `mjcf` with training's
  actuators, armature and solver options put on it. Actuators are rebuilt from `policy.json` in
  every case, in `joints` order, so `ctrl` is the target vector q* as it is."""
  import mujoco

  exported = folder / policy.scene.mjcf if policy.scene is not None else None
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
  prefix = _joint_prefix(spec, policy, path)
  if mjcf:
    _adopt_training_options(spec, policy, exported)
    _ensure_ground(spec)
  for actuator in list(spec.actuators):
    spec.delete(actuator)
  for joint in policy.joints:
    target = prefix + joint.name
    spec.joint(target).armature = joint.armature
    _add_position_actuator(spec, target, joint)
  try:
    model = spec.compile()
  except Exception as err:
    raise ValueError(f"{path}: does not compile with the policy's actuators ({err})") from err
  if not math.isclose(model.opt.timestep, policy.physics_dt_s, rel_tol=1e-9):
    raise ValueError(
      f"{path}: timestep {model.opt.timestep} != policy.json physics_dt_s {policy.physics_dt_s}"
    )
  return model, path


def _joint_prefix(spec, policy: PolicyFile, path: Path) -> str:
  """ "robot/" for mjlab's scene, "" for a robot's own MJCF; names the first missing joint."""
  names = {j.name for j in spec.joints}
  first = policy.joints[0].name
  prefix = "robot/" if f"robot/{first}" in names and first not in names else ""
  for joint in policy.joints:
    if prefix + joint.name not in names:
      raise ValueError(f"{path}: the model has no joint '{joint.name}' (policy.json joints)")
  return prefix


def _adopt_training_options(spec, policy: PolicyFile, exported: Path | None) -> None:
  import mujoco

  from cwi.deploy.export import SOLVER_OPTIONS

  if exported is not None and exported.is_file():
    trained = mujoco.MjSpec.from_file(str(exported)).option
    for name in SOLVER_OPTIONS:
      setattr(spec.option, name, getattr(trained, name))
  spec.option.timestep = policy.physics_dt_s


def _ensure_ground(spec) -> None:
  import mujoco

  if any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.worldbody.geoms):
    return
  spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.01])


def _add_position_actuator(spec, target: str, joint: PolicyJoint) -> None:
  """The actuator mjlab's `BuiltinPositionActuatorCfg` builds (mjlab.utils.spec): force =
  kp (ctrl - q) - kd qd, clamped to +-effort_limit, ctrl not limited."""
  import mujoco

  act = spec.add_actuator(name=target, target=target)
  act.trntype = mujoco.mjtTrn.mjTRN_JOINT
  act.dyntype = mujoco.mjtDyn.mjDYN_NONE
  act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
  act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
  act.gainprm[0] = joint.kp
  act.biasprm[1] = -joint.kp
  act.biasprm[2] = -joint.kd
  act.inheritrange = 0.0
  act.ctrllimited = False
  act.forcelimited = True
  act.forcerange[:] = [-joint.effort_limit, joint.effort_limit]
