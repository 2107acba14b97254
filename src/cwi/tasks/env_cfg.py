"""The CWI tasks' env cfgs (docs/env.md): one builder for the teacher, the deployable student (hand
keypoints only) and the student-joint comparison variant, on any robot with a `RobotSpec`.

Every variant computes the same privileged groups (`teacher`, `critic`, `amp`, `amp_cond`), so a
student env can run the teacher for distillation; the variants differ in the actor's group.
Weights of the paper's task terms come from `cwi.env.rewards`; everything marked "ours" is not
given by the paper. The term functions these cfgs name are the MDP's, in `cwi.env`.
"""

from __future__ import annotations

import math
from pathlib import Path

from mjlab.envs import ManagerBasedRlEnvCfg
from mjlab.envs import mdp as envs_mdp
from mjlab.envs.mdp.actions import JointPositionActionCfg
from mjlab.managers.command_manager import CommandTermCfg
from mjlab.managers.metrics_manager import MetricsTermCfg
from mjlab.managers.observation_manager import ObservationGroupCfg, ObservationTermCfg
from mjlab.managers.reward_manager import RewardTermCfg
from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.managers.termination_manager import TerminationTermCfg
from mjlab.scene import SceneCfg
from mjlab.sensor import ContactMatch, ContactSensorCfg
from mjlab.sim import MujocoCfg, SimulationCfg
from mjlab.tasks.velocity.mdp.observations import foot_contact
from mjlab.terrains import TerrainEntityCfg

from cwi.env import mdp
from cwi.env.amp import AMP_GROUP, amp_group_cfg
from cwi.env.commands import (
  HEAD_COMMAND,
  LOCO_COMMAND,
  UPPER_COMMAND,
  HeadCommandCfg,
  LocomotionCommandCfg,
  UpperReferenceCommandCfg,
  command_cfg,
)
from cwi.env.grouped import GroupedRewardTermCfg
from cwi.env.randomization import PRIVILEGED_PHYSICS_TERMS, RandomizationCfg, apply_randomization
from cwi.env.rewards import (
  ANG_VEL_SIGMA_RADPS,
  BASE_HEIGHT_SIGMA_M,
  LIN_VEL_SIGMA_MPS,
  PAPER_REWARD_TERMS,
  TRI_KEYPOINT_SIGMA_M,
  UPPER_DOF_SIGMA_RAD,
)
from cwi.robots import get_robot
from cwi.robots.spec import UPPER_KEY_ROLES, RobotSpec
from cwi.tasks.ids import VARIANTS, Variant

AMP_COND_GROUP = "amp_cond"
FOOT_CONTACT_SENSOR = "feet_ground_contact"

EPISODE_LENGTH_S = 20.0
FALL_ORIENTATION_RAD = math.radians(70.0)
FALL_HEIGHT_MARGIN_M = 0.05
"""The base may go this far below the lowest feasible squat height before it counts as a fall."""
UPPER_FAR_M = 0.5
"""The paper's failure criterion: mean K_u distance to the reference above 0.5 m."""
STUDENT_HISTORY = 10
"""Proprioceptive frames the student sees (ours: the paper does not fix H; HOVER uses 25)."""

REGULARIZER_WEIGHTS = {
  # Ours (the paper gives none): small next to the task terms (loco sum 8, upper sum 5).
  "flat_orientation": -0.5,
  "action_rate": -0.01,
  "joint_torques": -1.0e-5,
  "joint_limits": -1.0,
  "head_tracking": -1.0,
}


def make_env_cfg(
  robot: str,
  variant: Variant = "teacher",
  dataset: str | Path = "",
  num_envs: int = 4096,
  *,
  play: bool = False,
  randomization: RandomizationCfg | None = None,
  student_history: int = STUDENT_HISTORY,
) -> ManagerBasedRlEnvCfg:
  """The CWI task `variant` of `robot` on the dataset at `dataset` ("" = the synthetic one).

  `play` gives the viewer's variant (no randomisation, no time-out); `randomization` defaults to
  `RandomizationCfg()` for training.
  """
  if variant not in VARIANTS:
    raise ValueError(f"unknown CWI variant '{variant}'; expected one of {VARIANTS}")
  if student_history < 1:
    raise ValueError(f"student_history must be at least 1, got {student_history}")
  spec = get_robot(robot)
  observations = _observations(spec, student_history)
  if variant == "teacher":
    del observations["student"], observations["student_joint"]
  else:
    del observations["student_joint" if variant == "student" else "student"]
  commands: dict[str, CommandTermCfg] = {LOCO_COMMAND: LocomotionCommandCfg(robot=spec.name)}
  if spec.has_head:
    commands[HEAD_COMMAND] = HeadCommandCfg(robot=spec.name)
  # Last: its reset starts the episode from the data and reads the two commands above.
  commands[UPPER_COMMAND] = UpperReferenceCommandCfg(robot=spec.name, dataset=str(dataset))
  cfg = ManagerBasedRlEnvCfg(
    scene=SceneCfg(
      terrain=TerrainEntityCfg(terrain_type="plane"),
      entities={"robot": spec.entity_cfg()},
      sensors=(_foot_contact_sensor(spec),),
      num_envs=num_envs,
      env_spacing=2.0,
    ),
    observations=observations,
    actions={
      # The model's joint order is the policy order (tested); mjlab resolves joint actions in
      # model order whatever `preserve_order` says.
      "joint_pos": JointPositionActionCfg(
        entity_name="robot",
        actuator_names=spec.joint_names,
        scale=dict(spec.action_scale),
        use_default_offset=True,
      )
    },
    commands=commands,
    rewards=_rewards(spec),
    terminations=_terminations(spec),
    metrics=_metrics(spec),
    sim=SimulationCfg(
      nconmax=64,
      njmax=512,
      mujoco=MujocoCfg(timestep=spec.physics_dt, iterations=10, ls_iterations=20),
    ),
    decimation=spec.decimation,
    episode_length_s=EPISODE_LENGTH_S,
  )
  if play:
    cfg.episode_length_s = 1.0e9
    del cfg.terminations["time_out"]
    randomization = RandomizationCfg(enabled=False)
  noisy = [g for g in ("teacher", "student", "student_joint") if g in cfg.observations]
  apply_randomization(cfg, spec, randomization or RandomizationCfg(), noisy_groups=noisy)
  return cfg


def use_standing_starts(cfg: ManagerBasedRlEnvCfg) -> None:
  """Training episodes of `cfg` start standing (in place): no start state from the data (mjlab's
  `reset_scene_to_default` puts the robot at its nominal pose at the env origin, at rest) and no
  `upper_far` termination, since the arms then start away from their reference. The
  `--start-state standing` curriculum stage of `cwi train` (docs/cpu_recipe.md)."""
  command_cfg(cfg.commands, UPPER_COMMAND, UpperReferenceCommandCfg).reset = None
  cfg.terminations.pop("upper_far", None)


# Observations.


def _joints(spec: RobotSpec, names: tuple[str, ...] | None = None) -> SceneEntityCfg:
  names = spec.joint_names if names is None else names
  return SceneEntityCfg("robot", joint_names=names, preserve_order=True)


def _key_bodies(spec: RobotSpec) -> SceneEntityCfg:
  names = tuple(spec.upper_key_bodies[r] for r in UPPER_KEY_ROLES)
  return SceneEntityCfg("robot", body_names=names, preserve_order=True)


def _hand_sites(spec: RobotSpec) -> SceneEntityCfg:
  names = tuple(f.site for f in spec.hand_frames)
  return SceneEntityCfg("robot", site_names=names, preserve_order=True)


def _command(name: str) -> ObservationTermCfg:
  return ObservationTermCfg(func=envs_mdp.generated_commands, params={"command_name": name})


def proprio_terms(spec: RobotSpec, history: int | None = None) -> dict[str, ObservationTermCfg]:
  """What the robot senses about itself (the student's and the teacher's common part); these
  names are what `cwi.env.randomization` puts noise and delay on."""
  joints = {"asset_cfg": _joints(spec)}
  imu = {"sensor_name": "robot/imu_ang_vel"}
  n = history or 0  # 0: mjlab's default, no history.
  return {
    "base_ang_vel": ObservationTermCfg(func=envs_mdp.builtin_sensor, params=imu, history_length=n),
    "projected_gravity": ObservationTermCfg(func=envs_mdp.projected_gravity, history_length=n),
    "joint_pos": ObservationTermCfg(func=envs_mdp.joint_pos_rel, params=joints, history_length=n),
    "joint_vel": ObservationTermCfg(func=envs_mdp.joint_vel_rel, params=joints, history_length=n),
    "last_action": ObservationTermCfg(func=envs_mdp.last_action, history_length=n),
  }


def _observations(spec: RobotSpec, student_history: int) -> dict[str, ObservationGroupCfg]:
  privileged = {
    "base_lin_vel": ObservationTermCfg(
      func=envs_mdp.builtin_sensor, params={"sensor_name": "robot/imu_lin_vel"}
    ),
    "foot_contact": ObservationTermCfg(
      func=foot_contact, params={"sensor_name": FOOT_CONTACT_SENSOR}
    ),
    "base_height": ObservationTermCfg(func=mdp.base_height_obs),
    **PRIVILEGED_PHYSICS_TERMS(spec),
  }
  goal = {"loco_command": _command(LOCO_COMMAND)}
  if spec.has_head:
    goal["head_command"] = _command(HEAD_COMMAND)
  teacher = {
    **proprio_terms(spec),
    **privileged,
    **goal,
    "upper_reference": _command(UPPER_COMMAND),
  }
  student = {
    **proprio_terms(spec, history=student_history),
    "hand_keypoints": ObservationTermCfg(func=mdp.upper_reference_hands),
    **goal,
  }
  student_joint = {
    **student,
    "upper_joint_reference": ObservationTermCfg(func=mdp.upper_reference_joints),
  }
  return {
    "teacher": ObservationGroupCfg(teacher),
    # The critics see the teacher's input without noise or delay (set by randomisation).
    "critic": ObservationGroupCfg(dict(teacher)),
    "student": ObservationGroupCfg(student),
    "student_joint": ObservationGroupCfg(student_joint),
    AMP_GROUP: amp_group_cfg(spec.name),
    AMP_COND_GROUP: ObservationGroupCfg({"zero_velocity": ObservationTermCfg(mdp.amp_condition)}),
  }


def _foot_contact_sensor(spec: RobotSpec) -> ContactSensorCfg:
  pattern = "^(" + "|".join(spec.foot_bodies) + ")$"
  return ContactSensorCfg(
    name=FOOT_CONTACT_SENSOR,
    primary=ContactMatch(mode="subtree", pattern=pattern, entity="robot"),
    secondary=ContactMatch(mode="body", pattern="terrain"),
    fields=("found",),
    reduce="netforce",
    num_slots=1,
  )


# Rewards, terminations, metrics.


def _rewards(spec: RobotSpec) -> dict[str, RewardTermCfg]:
  """Every term a `GroupedRewardTermCfg` (typed as mjlab's base, which the env cfg's dict holds)."""
  w = {t.name: t.weight for t in PAPER_REWARD_TERMS}
  g = {t.name: t.group for t in PAPER_REWARD_TERMS}
  # Each regulariser goes with the group whose behaviour it mainly shapes: the base's tilt and the
  # legs' jitter, torques and limits with locomotion; the arms', waist's and neck's (and the neck
  # command, not in Tab. I) with upper-body tracking, so one critic is not charged for the other
  # body part's noise.
  r = REGULARIZER_WEIGHTS
  lower = _joints(spec, spec.lower_joints)
  upper_and_head = _joints(spec, spec.upper_joints + spec.head_joints)
  n_lower = len(spec.lower_joints)

  def actuators(names: tuple[str, ...]) -> dict[str, SceneEntityCfg]:
    cfg = SceneEntityCfg("robot", actuator_names=list(names), preserve_order=True)
    return {"asset_cfg": cfg}

  terms: dict[str, RewardTermCfg] = {
    # loco
    "lin_vel_xy": GroupedRewardTermCfg(
      func=mdp.lin_vel_xy_term,
      weight=w["lin_vel_xy"],
      params={"sigma": LIN_VEL_SIGMA_MPS},
      group=g["lin_vel_xy"],
    ),
    "ang_vel_z": GroupedRewardTermCfg(
      func=mdp.ang_vel_z_term,
      weight=w["ang_vel_z"],
      params={"sigma": ANG_VEL_SIGMA_RADPS},
      group=g["ang_vel_z"],
    ),
    "base_height": GroupedRewardTermCfg(
      func=mdp.base_height_term,
      weight=w["base_height"],
      params={"sigma": BASE_HEIGHT_SIGMA_M},
      group=g["base_height"],
    ),
    "flat_orientation": GroupedRewardTermCfg(
      func=envs_mdp.flat_orientation_l2, weight=r["flat_orientation"], group="loco"
    ),
    "action_rate_lower": GroupedRewardTermCfg(
      func=mdp.action_rate_l2_slice,
      weight=r["action_rate"],
      params={"start": 0, "stop": n_lower},
      group="loco",
    ),
    "joint_torques_lower": GroupedRewardTermCfg(
      func=envs_mdp.joint_torques_l2,
      weight=r["joint_torques"],
      params=actuators(spec.lower_joints),
      group="loco",
    ),
    "joint_limits_lower": GroupedRewardTermCfg(
      func=envs_mdp.joint_pos_limits,
      weight=r["joint_limits"],
      params={"asset_cfg": lower},
      group="loco",
    ),
    # upper
    "upper_dof_pos": GroupedRewardTermCfg(
      func=mdp.upper_dof_pos_term,
      weight=w["upper_dof_pos"],
      params={"asset_cfg": _joints(spec, spec.upper_joints), "sigma": UPPER_DOF_SIGMA_RAD},
      group=g["upper_dof_pos"],
    ),
    "tri_keypoint_pos": GroupedRewardTermCfg(
      func=mdp.tri_keypoint_term,
      weight=w["tri_keypoint_pos"],
      params={"asset_cfg": _key_bodies(spec), "sigma": TRI_KEYPOINT_SIGMA_M},
      group=g["tri_keypoint_pos"],
    ),
    "action_rate_upper": GroupedRewardTermCfg(
      func=mdp.action_rate_l2_slice,
      weight=r["action_rate"],
      params={"start": n_lower, "stop": spec.num_actions},
      group="upper",
    ),
    "joint_torques_upper": GroupedRewardTermCfg(
      func=envs_mdp.joint_torques_l2,
      weight=r["joint_torques"],
      params=actuators(spec.upper_joints + spec.head_joints),
      group="upper",
    ),
    "joint_limits_upper": GroupedRewardTermCfg(
      func=envs_mdp.joint_pos_limits,
      weight=r["joint_limits"],
      params={"asset_cfg": upper_and_head},
      group="upper",
    ),
  }
  if spec.has_head:
    terms["head_tracking"] = GroupedRewardTermCfg(
      func=mdp.head_error_sq,
      weight=r["head_tracking"],
      params={"asset_cfg": _joints(spec, spec.head_joints)},
      group="upper",
    )
  return terms


def _terminations(spec: RobotSpec) -> dict[str, TerminationTermCfg]:
  return {
    "time_out": TerminationTermCfg(func=envs_mdp.time_out, time_out=True),
    "fall": TerminationTermCfg(
      func=mdp.fall,
      params={
        "minimum_height": spec.feasible_base_height[0] - FALL_HEIGHT_MARGIN_M,
        "limit_angle": FALL_ORIENTATION_RAD,
      },
    ),
    "upper_far": TerminationTermCfg(
      func=mdp.upper_far, params={"asset_cfg": _key_bodies(spec), "threshold": UPPER_FAR_M}
    ),
  }


def _metrics(spec: RobotSpec) -> dict[str, MetricsTermCfg]:
  bodies = {"asset_cfg": _key_bodies(spec)}
  hands = {"asset_cfg": _hand_sites(spec)}
  metrics = {
    "upper_pos_error_m": MetricsTermCfg(func=mdp.upper_position_error, params=bodies),
    "upper_rot_error_rad": MetricsTermCfg(func=mdp.upper_rotation_error, params=bodies),
    "hand_pos_error_m": MetricsTermCfg(func=mdp.hand_position_error, params=hands),
    "hand_rot_error_rad": MetricsTermCfg(func=mdp.hand_rotation_error, params=hands),
    "lin_vel_error": MetricsTermCfg(func=mdp.lin_vel_error),
    "yaw_rate_error": MetricsTermCfg(func=mdp.yaw_rate_error),
    "height_error_m": MetricsTermCfg(func=mdp.height_error),
    "action_acc": MetricsTermCfg(func=envs_mdp.mean_action_acc),
  }
  if spec.has_head:
    metrics["head_error_rad"] = MetricsTermCfg(
      func=mdp.head_error, params={"asset_cfg": _joints(spec, spec.head_joints)}
    )
  return metrics
