"""RobotSpec: the single place that knows a humanoid's layout for CWI.

Everything else in the package (retargeting, tasks, learning, deployment) asks a RobotSpec for joint
names by group, key bodies, hand keypoint frames, the nominal pose, PD gains and action scales, and
never hard-codes a joint list. Quantities that the simulator uses (joint limits, armature, Kp/Kd,
effort limits) are read back from the model that mjlab compiles from `entity_cfg()`, so the joint
table always shows what is actually simulated.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, Literal

import mujoco
import numpy as np

if TYPE_CHECKING:  # mjlab is imported when an entity is built, not to read a robot's spec.
  from mjlab.actuator import BuiltinPositionActuatorCfg
  from mjlab.entity import EntityCfg
  from mjlab.utils.spec_config import CollisionCfg

JointGroup = Literal["lower", "upper", "head"]
Side = Literal["left", "right"]

SIDES: tuple[Side, Side] = ("left", "right")
# K_u and K_l of the paper, as roles; each robot maps a role to one of its bodies.
UPPER_KEY_ROLES: tuple[str, ...] = tuple(
  f"{side}_{part}" for side in SIDES for part in ("shoulder", "elbow", "wrist", "hand")
)
LOWER_KEY_ROLES: tuple[str, ...] = tuple(
  f"{side}_{part}" for side in SIDES for part in ("hip", "knee", "ankle")
)

# mjlab's convention for PD gains from reflected inertia (see its G1 constants): a 10 Hz natural
# frequency with damping ratio 2, and an action scale of a quarter of the effort limit over Kp.
NATURAL_FREQUENCY = 10.0 * 2.0 * math.pi
DAMPING_RATIO = 2.0
ACTION_SCALE_EFFORT_FRACTION = 0.25


# Joint naming shared by the humanoids we ship (Oli, G1); wrists differ in axis order per robot.
LEG_PARTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
WAIST_JOINTS = ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")
SHOULDER_ELBOW_PARTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")


def sided_joint_names(parts: Sequence[str]) -> tuple[str, ...]:
  """`left_<part>_joint` for every part, then the same on the right (the naming both robots use)."""
  return tuple(f"{side}_{part}_joint" for side in SIDES for part in parts)


def sided_key_bodies(parts: Mapping[str, str]) -> dict[str, str]:
  """Roles for both sides: {'hand': 'hand_link'} -> {'left_hand': 'left_hand_link', ...}."""
  return {f"{side}_{role}": f"{side}_{body}" for side in SIDES for role, body in parts.items()}


def pd_gains_from_armature(armature: float) -> tuple[float, float]:
  """(Kp, Kd) for a joint of this reflected inertia, following mjlab's convention."""
  stiffness = armature * NATURAL_FREQUENCY**2
  damping = 2.0 * DAMPING_RATIO * armature * NATURAL_FREQUENCY
  return stiffness, damping


@dataclass(frozen=True)
class CommandRanges:
  """Uniform sampling ranges of the locomotion goal g_l = [v_x, v_y, yaw rate, base height]."""

  lin_vel_x: tuple[float, float]
  """Forward velocity in the heading frame (m/s)."""
  lin_vel_y: tuple[float, float]
  """Lateral velocity in the heading frame (m/s)."""
  ang_vel_z: tuple[float, float]
  """Yaw rate (rad/s)."""
  base_height: tuple[float, float]
  """Height of the base body origin above the ground (m)."""

  def as_dict(self) -> dict[str, list[float]]:
    return {k: list(v) for k, v in self.__dict__.items()}


# Three points 0.1 m along the hand frame's axes: their base-frame positions are the 9-D keypoint
# pose (Allshire et al. 2022); a position error of the frame moves all three, a rotation error
# of theta moves them by about 0.1 * theta.
HAND_KEYPOINT_OFFSETS = ((0.1, 0.0, 0.0), (0.0, 0.1, 0.0), (0.0, 0.0, 0.1))

# The paper's command box (Sec. IV-A); v_y is not bounded there, we use +-0.3 m/s.
PAPER_COMMAND_RANGES = CommandRanges(
  lin_vel_x=(-0.5, 1.0), lin_vel_y=(-0.3, 0.3), ang_vel_z=(-1.2, 1.2), base_height=(0.17, 0.9)
)


@dataclass(frozen=True)
class HandKeypointFrame:
  """A hand frame and the three points rigidly attached to it that form the 9-D keypoint pose."""

  side: Side
  site: str
  """Site whose origin and orientation define the hand frame (x points out of the palm)."""
  body: str
  """Body the site is attached to."""
  keypoint_offsets: tuple[tuple[float, float, float], ...]
  """Three non-collinear points in the site frame (m)."""

  def __post_init__(self) -> None:
    offsets = np.asarray(self.keypoint_offsets, dtype=float)
    if offsets.shape != (3, 3):
      raise ValueError(
        f"hand frame '{self.site}': keypoint_offsets must be 3x3, got {offsets.shape}"
      )
    if np.linalg.matrix_rank(offsets[1:] - offsets[0], tol=1e-6) < 2:
      raise ValueError(f"hand frame '{self.site}': the three keypoints are collinear")


@dataclass(frozen=True)
class JointSpec:
  """One actuated joint as it is simulated."""

  name: str
  group: JointGroup
  lower: float
  """Lower position limit (rad)."""
  upper: float
  """Upper position limit (rad)."""
  effort_limit: float
  """Actuator torque limit (N m)."""
  velocity_limit: float
  """Joint speed limit (rad/s); not enforced by the simulator, used for limits and safety."""
  armature: float
  """Reflected rotor inertia (kg m^2)."""
  stiffness: float
  """PD proportional gain Kp (N m / rad)."""
  damping: float
  """PD derivative gain Kd (N m s / rad)."""
  nominal: float
  """Nominal angle q0 (rad)."""
  action_scale: float
  """alpha in q* = q0 + alpha * a (rad)."""


def resolve_by_pattern(
  patterns: Mapping[str, Any], name: str, what: str, default: Any = None
) -> Any:
  """Value of the first pattern that fully matches `name` (mjlab-style regex tables)."""
  for pattern, value in patterns.items():
    if re.fullmatch(pattern, name):
      return value
  if default is None:
    raise KeyError(f"no {what} pattern matches joint '{name}' (patterns: {list(patterns)})")
  return default


@dataclass(frozen=True)
class RobotSpec:
  """Typed description of a humanoid for CWI."""

  name: str
  description: str
  spec_fn: Callable[[], mujoco.MjSpec]
  """Loads the robot's MJCF (without actuators) as a fresh MjSpec."""
  lower_joints: tuple[str, ...]
  upper_joints: tuple[str, ...]
  head_joints: tuple[str, ...]
  base_body: str
  imu_site: str
  foot_bodies: tuple[str, str]
  """(left, right) foot bodies."""
  sole_sites: tuple[str, str]
  """(left, right) sites at the centre of each sole, on the contact surface."""
  upper_key_bodies: Mapping[str, str]
  """K_u: role in UPPER_KEY_ROLES -> body name."""
  lower_key_bodies: Mapping[str, str]
  """K_l: role in LOWER_KEY_ROLES -> body name."""
  head_body: str | None
  """Body that carries the head (and the VR headset pose at deployment); None if headless."""
  hand_frames: tuple[HandKeypointFrame, HandKeypointFrame]
  nominal_joint_pos: Mapping[str, float]
  """Regex -> q0 (rad); joints matched by no pattern are at 0."""
  actuators_fn: Callable[[], tuple[BuiltinPositionActuatorCfg, ...]]
  """Builds the PD actuators (mjlab cfgs; `actuators`): called when they are first read, so that
  a spec is built, and its kinematics used (retargeting), without importing mjlab."""
  velocity_limits: Mapping[str, float]
  """Regex -> joint speed limit (rad/s)."""
  action_scale: Mapping[str, float]
  """Regex -> alpha (rad)."""
  feasible_base_height: tuple[float, float]
  """Base heights reachable standing on flat feet (cwi.robots.feasibility; regression-tested)."""
  collisions_fn: Callable[[], tuple[CollisionCfg, ...]] = tuple
  """Builds the collision settings (mjlab cfgs; `collisions`), as `actuators_fn`."""
  soft_joint_pos_limit_factor: float = 0.9
  requested_command_ranges: CommandRanges = PAPER_COMMAND_RANGES
  physics_dt: float = 0.005
  """Physics step (s): 200 Hz."""
  decimation: int = 4
  """Physics steps per policy step: 50 Hz policy."""
  notes: tuple[str, ...] = field(default_factory=tuple)

  def __post_init__(self) -> None:
    names = self.joint_names
    if len(set(names)) != len(names):
      raise ValueError(f"robot '{self.name}': a joint is listed in two groups")
    if set(self.upper_key_bodies) != set(UPPER_KEY_ROLES):
      raise ValueError(f"robot '{self.name}': upper_key_bodies must map exactly {UPPER_KEY_ROLES}")
    if set(self.lower_key_bodies) != set(LOWER_KEY_ROLES):
      raise ValueError(f"robot '{self.name}': lower_key_bodies must map exactly {LOWER_KEY_ROLES}")
    if tuple(f.side for f in self.hand_frames) != SIDES:
      raise ValueError(f"robot '{self.name}': hand_frames must be (left, right)")

  # Layout.

  @property
  def joint_names(self) -> tuple[str, ...]:
    """All actuated joints in policy order: lower, upper, head."""
    return self.lower_joints + self.upper_joints + self.head_joints

  @property
  def num_actions(self) -> int:
    return len(self.joint_names)

  @property
  def policy_dt(self) -> float:
    return self.physics_dt * self.decimation

  @property
  def has_head(self) -> bool:
    return len(self.head_joints) > 0

  def group_of(self, joint: str) -> JointGroup:
    for group, names in (
      ("lower", self.lower_joints),
      ("upper", self.upper_joints),
      ("head", self.head_joints),
    ):
      if joint in names:
        return group  # type: ignore[return-value]
    raise KeyError(f"robot '{self.name}' has no actuated joint '{joint}'")

  def nominal_pose(self) -> dict[str, float]:
    """q0 by joint name."""
    return {
      j: float(resolve_by_pattern(self.nominal_joint_pos, j, "q0", 0.0)) for j in self.joint_names
    }

  @cached_property
  def actuators(self) -> tuple[BuiltinPositionActuatorCfg, ...]:
    return tuple(self.actuators_fn())

  @cached_property
  def collisions(self) -> tuple[CollisionCfg, ...]:
    return tuple(self.collisions_fn())

  # Models.

  def compile_raw_model(self) -> mujoco.MjModel:
    """The MJCF as written (no mjlab actuators)."""
    return self.spec_fn().compile()

  def nominal_kinematics(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The raw model and its kinematics at q0, base upright at the origin."""
    model = self.compile_raw_model()
    data = mujoco.MjData(model)
    set_joint_positions(model, data, self.nominal_pose())
    data.qpos[:3] = 0.0
    data.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    mujoco.mj_kinematics(model, data)
    return model, data

  @cached_property
  def standing_base_height(self) -> float:
    """Base height at q0 with the lower sole on the ground (flat terrain)."""
    _, data = self.nominal_kinematics()
    sole_z = min(data.site(s).xpos[2] for s in self.sole_sites)
    return float(data.body(self.base_body).xpos[2] - sole_z)

  def entity_cfg(self) -> EntityCfg:
    """A fresh mjlab EntityCfg: articulation, PD actuators, collisions, standing at q0."""
    from mjlab.entity import EntityArticulationInfoCfg, EntityCfg

    return EntityCfg(
      init_state=EntityCfg.InitialStateCfg(
        pos=(0.0, 0.0, self.standing_base_height),
        joint_pos=self.nominal_pose(),
        joint_vel={".*": 0.0},
      ),
      collisions=self.collisions,
      spec_fn=self.spec_fn,
      articulation=EntityArticulationInfoCfg(
        actuators=self.actuators, soft_joint_pos_limit_factor=self.soft_joint_pos_limit_factor
      ),
    )

  def compile_sim_model(self) -> mujoco.MjModel:
    """The model mjlab simulates: the MJCF plus actuators, armature and collision settings."""
    from mjlab.entity import Entity

    return Entity(self.entity_cfg()).spec.compile()

  @cached_property
  def joints(self) -> tuple[JointSpec, ...]:
    """Joint table in policy order, read from the simulated model."""
    model = self.compile_sim_model()
    nominal = self.nominal_pose()
    table = []
    for name in self.joint_names:
      jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
      if jid < 0:
        raise KeyError(f"robot '{self.name}': joint '{name}' is not in the model")
      act = [a for a in range(model.nu) if model.actuator_trnid[a, 0] == jid]
      if len(act) != 1:
        raise ValueError(
          f"robot '{self.name}': joint '{name}' has {len(act)} actuators, expected 1"
        )
      a = act[0]
      lower, upper = (float(x) for x in model.jnt_range[jid])
      table.append(
        JointSpec(
          name=name,
          group=self.group_of(name),
          lower=lower,
          upper=upper,
          effort_limit=float(model.actuator_forcerange[a, 1]),
          velocity_limit=float(resolve_by_pattern(self.velocity_limits, name, "velocity limit")),
          armature=float(model.dof_armature[model.jnt_dofadr[jid]]),
          stiffness=float(model.actuator_gainprm[a, 0]),
          damping=float(-model.actuator_biasprm[a, 2]),
          nominal=nominal[name],
          action_scale=float(resolve_by_pattern(self.action_scale, name, "action scale")),
        )
      )
    return tuple(table)

  def joint(self, name: str) -> JointSpec:
    for j in self.joints:
      if j.name == name:
        return j
    raise KeyError(f"robot '{self.name}' has no actuated joint '{name}'")

  @property
  def command_ranges(self) -> CommandRanges:
    """The requested command box, with the base height clipped to what the robot can reach."""
    req = self.requested_command_ranges
    lo = max(req.base_height[0], self.feasible_base_height[0])
    hi = min(req.base_height[1], self.feasible_base_height[1])
    return CommandRanges(req.lin_vel_x, req.lin_vel_y, req.ang_vel_z, (round(lo, 3), round(hi, 3)))

  def to_dict(self) -> dict[str, Any]:
    """Everything `cwi robots show --json` prints."""
    return {
      "name": self.name,
      "description": self.description,
      "num_actions": self.num_actions,
      "physics_dt": self.physics_dt,
      "policy_dt": self.policy_dt,
      "joint_groups": {
        "lower": list(self.lower_joints),
        "upper": list(self.upper_joints),
        "head": list(self.head_joints),
      },
      "joints": [dict(j.__dict__) for j in self.joints],
      "base_body": self.base_body,
      "imu_site": self.imu_site,
      "foot_bodies": list(self.foot_bodies),
      "sole_sites": list(self.sole_sites),
      "head_body": self.head_body,
      "upper_key_bodies": dict(self.upper_key_bodies),
      "lower_key_bodies": dict(self.lower_key_bodies),
      "hand_frames": [
        {
          "side": f.side,
          "site": f.site,
          "body": f.body,
          "keypoint_offsets": [list(p) for p in f.keypoint_offsets],
        }
        for f in self.hand_frames
      ],
      "standing_base_height": round(self.standing_base_height, 4),
      "feasible_base_height": list(self.feasible_base_height),
      "requested_command_ranges": self.requested_command_ranges.as_dict(),
      "command_ranges": self.command_ranges.as_dict(),
      "notes": list(self.notes),
    }


def set_joint_positions(model: mujoco.MjModel, data: mujoco.MjData, q: Mapping[str, float]) -> None:
  """Write hinge angles into qpos by joint name."""
  for name, value in q.items():
    data.qpos[model.joint(name).qposadr[0]] = value
