"""A first teacher environment (docs/env.md, slices 3/4, smallest real part): the CWI scene with a
locomotion goal and an upper-body reference from M_u, the teacher / critic observation groups, the
paper's task rewards and fall / time-out terminations.

Not here yet: the reset writer (episodes start at q0, not from data), the head command, AMP
observations, randomisation, metrics and the registry. Per-group rewards: build the env as
`cwi.env.grouped.CwiRlEnv`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import torch
from mjlab.envs import ManagerBasedRlEnvCfg
from mjlab.envs import mdp as envs_mdp
from mjlab.envs.mdp.actions import JointPositionActionCfg
from mjlab.managers.command_manager import CommandTerm, CommandTermCfg
from mjlab.managers.observation_manager import ObservationGroupCfg, ObservationTermCfg
from mjlab.managers.reward_manager import RewardTermCfg
from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.managers.termination_manager import TerminationTermCfg
from mjlab.scene import SceneCfg
from mjlab.sim import MujocoCfg, SimulationCfg
from mjlab.terrains import TerrainEntityCfg
from mjlab.utils.lab_api.math import matrix_from_quat

from cwi.datasets.upper import Split
from cwi.env import rewards as cwi_rewards
from cwi.env.commands import sample_locomotion_goals
from cwi.env.reference import UpperReference
from cwi.env.sampling import AdaptiveFrameSampler
from cwi.robots import get_robot
from cwi.robots.spec import UPPER_KEY_ROLES, RobotSpec

if TYPE_CHECKING:
  from mjlab.entity import Entity
  from mjlab.envs import ManagerBasedRlEnv

LOCO_COMMAND = "loco"
UPPER_COMMAND = "upper"
ZERO_VELOCITY_SHARE = 0.25
EPISODE_LENGTH_S = 20.0
FALL_ORIENTATION_RAD = math.radians(70.0)
FALL_HEIGHT_MARGIN_M = 0.05
"""The base may go this far below the lowest feasible squat height before it counts as a fall."""
ACTION_RATE_WEIGHT = -0.01
"""Ours (the paper gives no regulariser weights): small next to the task terms (sum 13)."""


# Commands.


class LocomotionCommand(CommandTerm):
  """g_l = [v_x, v_y, yaw rate, base height] (N, 4), uniform over the robot's command box, with a
  share of zero-velocity goals (stand / squat); `zero_velocity` (N,) flags those."""

  cfg: LocomotionCommandCfg

  def __init__(self, cfg: LocomotionCommandCfg, env: ManagerBasedRlEnv) -> None:
    super().__init__(cfg, env)
    self.spec = get_robot(cfg.robot)
    self.robot: Entity = env.scene[cfg.entity_name]
    self.goal = torch.zeros(self.num_envs, 4, device=self.device)
    self.zero_velocity = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
    self.metrics["error_vel_xy"] = torch.zeros(self.num_envs, device=self.device)
    self.metrics["error_height"] = torch.zeros(self.num_envs, device=self.device)

  @property
  def command(self) -> torch.Tensor:
    return self.goal

  def _update_metrics(self) -> None:
    # Episode means of the tracking errors (summed per step, divided by the episode's steps).
    steps = self._env.max_episode_length
    vel = heading_frame_lin_vel_xy(self.robot)
    self.metrics["error_vel_xy"] += torch.norm(vel - self.goal[:, :2], dim=-1) / steps
    height = base_height(self._env, self.robot)
    self.metrics["error_height"] += (height - self.goal[:, 3]).abs() / steps

  def _resample_command(self, env_ids: torch.Tensor) -> None:
    goals, standing = sample_locomotion_goals(
      len(env_ids), self.spec.command_ranges, self.cfg.zero_velocity_share
    )
    self.goal[env_ids] = goals.to(self.device)
    self.zero_velocity[env_ids] = standing.to(self.device)

  def _update_command(self, env_ids: torch.Tensor | None) -> None:
    del env_ids  # The goal is constant between resamples.


@dataclass(kw_only=True)
class LocomotionCommandCfg(CommandTermCfg):
  robot: str
  entity_name: str = "robot"
  zero_velocity_share: float = ZERO_VELOCITY_SHARE
  resampling_time_range: tuple[float, float] = (4.0, 8.0)

  def build(self, env: ManagerBasedRlEnv) -> LocomotionCommand:
    return LocomotionCommand(self, env)


class UpperReferenceCommand(CommandTerm):
  """Per env a global frame index into the M_u train split: drawn at reset, advanced one frame per
  env step, redrawn (without moving the robot) when its clip ends.

  `command` is the reference the teacher sees: q_u (17) and the K_u keypoints in the base frame
  (K x 3 x 3, flattened), at the current frame.
  """

  cfg: UpperReferenceCommandCfg

  def __init__(self, cfg: UpperReferenceCommandCfg, env: ManagerBasedRlEnv) -> None:
    super().__init__(cfg, env)
    self.reference = UpperReference(Path(cfg.dataset) / "upper", cfg.split, device=self.device)
    fps = 1.0 / env.step_dt
    if not torch.allclose(self.reference.fps, torch.tensor(fps, device=self.device), rtol=1e-4):
      raise ValueError(
        f"{cfg.dataset}: clips at {self.reference.fps.unique().tolist()} fps, the env steps at "
        f"{fps} Hz; the reference advances one frame per env step"
      )
    self.sampler = AdaptiveFrameSampler(self.reference.clip_offsets, fps, device=self.device)
    self.frame = self.sampler.sample(self.num_envs, adaptive=False)
    self.ref: dict[str, torch.Tensor] = self.reference.frames(self.frame)

  @property
  def command(self) -> torch.Tensor:
    return torch.cat(
      [self.ref["joint_pos"], self.ref["body_keypoints"].reshape(self.num_envs, -1)], dim=-1
    )

  def reset(self, env_ids: torch.Tensor | slice | None) -> dict[str, float]:
    if self.cfg.adaptive and isinstance(env_ids, torch.Tensor):
      # Failures (not time-outs) count against the bin where the episode ended; the termination
      # manager is reset after the commands, so `terminated` still holds this episode's value.
      failed = env_ids[self._env.termination_manager.terminated[env_ids]]
      self.sampler.record_failures(self.frame[failed])
    return super().reset(env_ids)

  def _update_metrics(self) -> None:
    pass

  def _resample_command(self, env_ids: torch.Tensor) -> None:
    self.frame[env_ids] = self.sampler.sample(len(env_ids), adaptive=self.cfg.adaptive)
    self.ref = self.reference.frames(self.frame)

  def _update_command(self, env_ids: torch.Tensor | None) -> None:
    if env_ids is None:
      # The per-step path also runs for envs reset in this very step (with dt = 0): they keep
      # their start frame, so frame = start + episode_length within a clip.
      running = self._env.episode_length_buf > 0
      nxt, ended = self.reference.advance(self.frame)
      self.frame = torch.where(running, nxt, self.frame)
      ended &= running
      if ended.any():
        ids = ended.nonzero().flatten()
        self.frame[ids] = self.sampler.sample(len(ids), adaptive=self.cfg.adaptive)
      if self.cfg.adaptive:
        self.sampler.step()
    self.ref = self.reference.frames(self.frame)


@dataclass(kw_only=True)
class UpperReferenceCommandCfg(CommandTermCfg):
  dataset: str
  """A CWI dataset folder (the one holding `upper/`)."""
  split: Split = "train"
  adaptive: bool = False
  """Adaptive start frames (failure-weighted bins); False draws uniformly over all frames."""
  # Only resets draw a start frame; clip ends are handled per step.
  resampling_time_range: tuple[float, float] = (1.0e9, 1.0e9)

  def build(self, env: ManagerBasedRlEnv) -> UpperReferenceCommand:
    return UpperReferenceCommand(self, env)


# Robot-side quantities.


def heading_frame_lin_vel_xy(robot: Entity) -> torch.Tensor:
  """(N, 2) planar base velocity in the heading frame (as M_l and the goal are expressed)."""
  heading = robot.data.heading_w
  c, s = torch.cos(heading), torch.sin(heading)
  v = robot.data.root_link_lin_vel_w
  return torch.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], dim=-1)


def base_height(env: ManagerBasedRlEnv, robot: Entity) -> torch.Tensor:
  """(N,) base origin above the env origin (flat ground: above the ground)."""
  return robot.data.root_link_pos_w[:, 2] - env.scene.env_origins[:, 2]


def upper_keypoints_b(robot: Entity, body_ids: list[int], offsets: torch.Tensor) -> torch.Tensor:
  """(N, K, 3, 3) the three keypoints of each K_u link in the base frame, as M_u stores them."""
  base_rot = matrix_from_quat(robot.data.root_link_quat_w)
  base_pos = robot.data.root_link_pos_w
  link_rot = matrix_from_quat(robot.data.body_link_quat_w[:, body_ids])
  link_pos = robot.data.body_link_pos_w[:, body_ids]
  points_w = link_pos[:, :, None] + torch.einsum("nkij,kpj->nkpi", link_rot, offsets)
  return torch.einsum("nji,nkpj->nkpi", base_rot, points_w - base_pos[:, None, None])


# Reward terms (raw values; weights in the cfg).


def _robot(env: ManagerBasedRlEnv) -> Entity:
  return env.scene["robot"]


def lin_vel_xy_term(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = env.command_manager.get_command(LOCO_COMMAND)
  return cwi_rewards.lin_vel_xy_reward(heading_frame_lin_vel_xy(_robot(env)), goal[:, :2])


def ang_vel_z_term(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = env.command_manager.get_command(LOCO_COMMAND)
  return cwi_rewards.ang_vel_z_reward(_robot(env).data.root_link_ang_vel_w[:, 2], goal[:, 2])


def base_height_term(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = env.command_manager.get_command(LOCO_COMMAND)
  return cwi_rewards.base_height_reward(base_height(env, _robot(env)), goal[:, 3])


def upper_dof_pos_term(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  term: UpperReferenceCommand = env.command_manager.get_term(UPPER_COMMAND)
  q = _robot(env).data.joint_pos[:, asset_cfg.joint_ids]
  return cwi_rewards.upper_dof_pos_reward(q, term.ref["joint_pos"])


def tri_keypoint_term(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  term: UpperReferenceCommand = env.command_manager.get_term(UPPER_COMMAND)
  points = upper_keypoints_b(
    _robot(env), list(asset_cfg.body_ids), term.reference.key_keypoint_offsets
  )
  return cwi_rewards.tri_keypoint_reward(points, term.ref["body_keypoints"])


# Terminations.


def fall(env: ManagerBasedRlEnv, minimum_height: float, limit_angle: float) -> torch.Tensor:
  """Base below `minimum_height` above the ground, or tilted more than `limit_angle`."""
  low = base_height(env, _robot(env)) < minimum_height
  return low | envs_mdp.bad_orientation(env, limit_angle)


# The cfg.


def make_teacher_env_cfg(robot: str, dataset: str | Path, num_envs: int) -> ManagerBasedRlEnvCfg:
  """The teacher task of `robot` on the CWI dataset at `dataset`, with `num_envs` copies."""
  spec = get_robot(robot)
  weights = {t.name: t.weight for t in cwi_rewards.PAPER_REWARD_TERMS}
  upper_joints = SceneEntityCfg("robot", joint_names=spec.upper_joints, preserve_order=True)
  key_bodies = SceneEntityCfg(
    "robot",
    body_names=tuple(spec.upper_key_bodies[r] for r in UPPER_KEY_ROLES),
    preserve_order=True,
  )
  teacher_terms = {
    "base_ang_vel": ObservationTermCfg(
      func=envs_mdp.builtin_sensor, params={"sensor_name": "robot/imu_ang_vel"}
    ),
    "projected_gravity": ObservationTermCfg(func=envs_mdp.projected_gravity),
    "joint_pos": ObservationTermCfg(func=envs_mdp.joint_pos_rel, params=_policy_joints(spec)),
    "joint_vel": ObservationTermCfg(func=envs_mdp.joint_vel_rel, params=_policy_joints(spec)),
    "last_action": ObservationTermCfg(func=envs_mdp.last_action),
    "loco_command": ObservationTermCfg(
      func=envs_mdp.generated_commands, params={"command_name": LOCO_COMMAND}
    ),
    "upper_reference": ObservationTermCfg(
      func=envs_mdp.generated_commands, params={"command_name": UPPER_COMMAND}
    ),
  }
  critic_terms = {
    **teacher_terms,
    "base_lin_vel": ObservationTermCfg(
      func=envs_mdp.builtin_sensor, params={"sensor_name": "robot/imu_lin_vel"}
    ),
  }
  return ManagerBasedRlEnvCfg(
    scene=SceneCfg(
      terrain=TerrainEntityCfg(terrain_type="plane"),
      entities={"robot": spec.entity_cfg()},
      num_envs=num_envs,
      env_spacing=2.0,
    ),
    observations={
      "teacher": ObservationGroupCfg(teacher_terms),
      "critic": ObservationGroupCfg(critic_terms),
    },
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
    commands={
      LOCO_COMMAND: LocomotionCommandCfg(robot=spec.name),
      UPPER_COMMAND: UpperReferenceCommandCfg(dataset=str(dataset)),
    },
    rewards={
      "lin_vel_xy": RewardTermCfg(func=lin_vel_xy_term, weight=weights["lin_vel_xy"]),
      "ang_vel_z": RewardTermCfg(func=ang_vel_z_term, weight=weights["ang_vel_z"]),
      "base_height": RewardTermCfg(func=base_height_term, weight=weights["base_height"]),
      "upper_dof_pos": RewardTermCfg(
        func=upper_dof_pos_term,
        weight=weights["upper_dof_pos"],
        params={"asset_cfg": upper_joints},
      ),
      "tri_keypoint_pos": RewardTermCfg(
        func=tri_keypoint_term,
        weight=weights["tri_keypoint_pos"],
        params={"asset_cfg": key_bodies},
      ),
      "action_rate": RewardTermCfg(func=envs_mdp.action_rate_l2, weight=ACTION_RATE_WEIGHT),
    },
    terminations={
      "time_out": TerminationTermCfg(func=envs_mdp.time_out, time_out=True),
      "fall": TerminationTermCfg(
        func=fall,
        params={
          "minimum_height": spec.feasible_base_height[0] - FALL_HEIGHT_MARGIN_M,
          "limit_angle": FALL_ORIENTATION_RAD,
        },
      ),
    },
    sim=SimulationCfg(
      nconmax=64,
      njmax=512,
      mujoco=MujocoCfg(timestep=spec.physics_dt, iterations=10, ls_iterations=20),
    ),
    decimation=spec.decimation,
    episode_length_s=EPISODE_LENGTH_S,
  )


def _policy_joints(spec: RobotSpec) -> dict[str, SceneEntityCfg]:
  return {"asset_cfg": SceneEntityCfg("robot", joint_names=spec.joint_names, preserve_order=True)}
