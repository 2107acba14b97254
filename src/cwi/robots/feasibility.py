"""What a robot can physically do, computed from its model.

- `base_height_range`: the lowest and highest base heights reachable standing on both feet, soles
  flat on the ground, within joint limits, with the centre of mass over the feet (static balance).
  The paper's command box asks h in [0.17, 0.9] m; a robot whose legs cannot reach a bound gets the
  feasible bound instead (RobotSpec.command_ranges).
- `passive_standing_margin`: whether PD at q0 alone can hold the robot up. Leaning the whole robot
  by a small angle about the ankles costs a gravity torque m g h_com per radian; the ankle pitch
  PD springs push back with the sum of their stiffnesses. Below a margin of 1 the robot falls
  unless a policy balances it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import minimize

from cwi.robots.spec import RobotSpec, set_joint_positions

# Per-leg joint roles and how each mirrors from the left leg to the right one (sagittal symmetry).
_LEG_ROLES = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
_MIRROR = {
  "hip_pitch": 1.0,
  "hip_roll": -1.0,
  "hip_yaw": -1.0,
  "knee": 1.0,
  "ankle_pitch": 1.0,
  "ankle_roll": -1.0,
}


# A pose counts only with the soles at least this far apart sideways (per foot, from the midline)
# and the knee and hip joints at least this high above the soles.
MIN_HALF_STANCE_WIDTH = 0.05
MIN_JOINT_CLEARANCE = 0.08
# In a squat the pelvis may lean forward but stays recognisably upright (rad, +: forward).
SQUAT_BASE_PITCH_RANGE = (-0.2, 0.8)


@dataclass(frozen=True)
class BaseHeightRange:
  lowest: float
  highest: float
  lowest_pose: dict[str, float]
  highest_pose: dict[str, float]


def _leg_joint(spec: RobotSpec, side: str, role: str) -> str:
  matches = [j for j in spec.lower_joints if j.startswith(side) and role in j]
  if len(matches) != 1:
    raise ValueError(f"robot '{spec.name}': cannot identify the {side} {role} joint")
  return matches[0]


def _support_x(model: mujoco.MjModel, foot_body: str, sole_site: str) -> tuple[float, float]:
  """Heel and toe x of a foot's collision geometry, relative to its sole site, in the foot frame."""
  body = model.body(foot_body).id
  xs = []
  for g in range(model.ngeom):
    if model.geom_bodyid[g] != body or model.geom_contype[g] == model.geom_conaffinity[g] == 0:
      continue
    center, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
    corners = center + half * np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[g])
    xs.extend((model.geom_pos[g] + corners @ rot.reshape(3, 3).T)[:, 0])
  if not xs:
    raise ValueError(f"foot body '{foot_body}' has no collision geometry")
  site_x = model.site(sole_site).pos[0] if model.site(sole_site).bodyid[0] == body else 0.0
  return min(xs) - site_x, max(xs) - site_x


def base_height_range(spec: RobotSpec) -> BaseHeightRange:
  """Lowest and highest statically balanced base height with both soles flat on the ground."""
  model = spec.compile_raw_model()
  data = mujoco.MjData(model)
  root_body = model.body(spec.base_body).id
  left_joints = [_leg_joint(spec, "left", r) for r in _LEG_ROLES]
  right_joints = [_leg_joint(spec, "right", r) for r in _LEG_ROLES]
  lower = np.array([model.joint(j).range[0] for j in left_joints])
  upper = np.array([model.joint(j).range[1] for j in left_joints])
  # The mirrored right leg must stay within its own limits too.
  for i, (j, role) in enumerate(zip(right_joints, _LEG_ROLES, strict=True)):
    lo, hi = model.joint(j).range * _MIRROR[role]
    lower[i], upper[i] = max(lower[i], min(lo, hi)), min(upper[i], max(lo, hi))
  heel, toe = _support_x(model, spec.foot_bodies[0], spec.sole_sites[0])
  q_nominal = spec.nominal_pose()

  def pose(x: np.ndarray) -> dict[str, float]:
    legs, pitch = x[:6], x[6]
    q = dict(q_nominal)
    for role, value, lj, rj in zip(_LEG_ROLES, legs, left_joints, right_joints, strict=True):
      q[lj], q[rj] = float(value), float(value * _MIRROR[role])
    q["__base_pitch__"] = float(pitch)
    return q

  def forward(x: np.ndarray):
    data.qpos[:] = model.qpos0
    q = pose(x)
    pitch = q.pop("__base_pitch__")
    data.qpos[3:7] = (np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0)
    set_joint_positions(model, data, q)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    site = data.site(spec.sole_sites[0])
    return site.xpos.copy(), site.xmat.reshape(3, 3).copy(), data.subtree_com[root_body].copy()

  def height(x):  # base origin above the left sole (the right one mirrors it)
    sole = forward(x)[0]
    return data.xpos[root_body][2] - sole[2]

  def flat_feet(x):
    rot = forward(x)[1]
    # Sole z-axis vertical and the foot pointing along the heading (no toe-in/out).
    return np.array([rot[0, 2], rot[1, 2], rot[1, 0]])

  knee_body = model.joint(left_joints[3]).bodyid[0]
  hip_body = model.joint(left_joints[0]).bodyid[0]

  def clear_of_ground(x):
    sole = forward(x)[0]
    return np.array(
      [
        sole[1] - MIN_HALF_STANCE_WIDTH,  # feet apart
        data.xpos[knee_body][2] - sole[2] - MIN_JOINT_CLEARANCE,
        data.xpos[hip_body][2] - sole[2] - MIN_JOINT_CLEARANCE,
      ]
    )

  def balanced(x):
    sole, rot, com = forward(x)
    along = rot[:, 0]
    s = float(np.dot(com - sole, along) / max(np.linalg.norm(along[:2]), 1e-9))
    return np.array([s - heel, toe - s])

  def solve(sign: float, pitch_bounds: tuple[float, float]) -> np.ndarray:
    best = None
    for knee in np.linspace(0.2, upper[3], 5):
      x0 = np.zeros(7)
      x0[3] = min(knee, upper[3])
      x0[0], x0[4] = -0.5 * x0[3], -0.5 * x0[3]
      x0[:6] = np.clip(x0[:6], lower, upper)
      result = minimize(
        lambda x: sign * height(x),
        x0,
        method="SLSQP",
        bounds=[*zip(lower, upper, strict=True), pitch_bounds],
        constraints=[
          {"type": "eq", "fun": flat_feet},
          {"type": "ineq", "fun": balanced},
          {"type": "ineq", "fun": clear_of_ground},
        ],
        options={"maxiter": 300, "ftol": 1e-9},
      )
      ok = (
        np.all(np.abs(flat_feet(result.x)) < 1e-4)
        and np.all(balanced(result.x) > -1e-4)
        and np.all(clear_of_ground(result.x) > -1e-4)
      )
      if ok and (best is None or sign * height(result.x) < sign * height(best)):
        best = result.x
    if best is None:
      raise RuntimeError(f"robot '{spec.name}': no balanced flat-footed pose found")
    return best

  # Standing tall means an upright pelvis; squatting may lean it forward.
  low, high = solve(+1.0, SQUAT_BASE_PITCH_RANGE), solve(-1.0, (0.0, 0.0))

  def clean(x):
    q = pose(x)
    pose_out = {k: round(v, 4) for k, v in q.items() if k in spec.lower_joints}
    pose_out["base_pitch"] = round(q.pop("__base_pitch__"), 4)
    return pose_out

  return BaseHeightRange(float(height(low)), float(height(high)), clean(low), clean(high))


def passive_standing_margin(spec: RobotSpec) -> float:
  """Sum of ankle-pitch PD stiffnesses over m g h_com at q0 (> 1: PD alone can hold q0)."""
  model = spec.compile_raw_model()
  data = mujoco.MjData(model)
  data.qpos[:] = model.qpos0
  set_joint_positions(model, data, spec.nominal_pose())
  mujoco.mj_kinematics(model, data)
  mujoco.mj_comPos(model, data)
  root = model.body(spec.base_body).id
  com_height = data.subtree_com[root][2] - min(data.site(s).xpos[2] for s in spec.sole_sites)
  mass = float(model.body_subtreemass[root])
  gravity = float(np.linalg.norm(model.opt.gravity))
  ankle_stiffness = sum(j.stiffness for j in spec.joints if "ankle_pitch" in j.name)
  return ankle_stiffness / (mass * gravity * com_height)
