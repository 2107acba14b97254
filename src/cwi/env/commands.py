"""The CWI commands (paper Sec. III): the locomotion goal g_l, the head command (robots with a neck)
and the upper-body reference from M_u, which also starts every episode from the motion data.

Command order in the cfg matters (docs/env.md, D3): `loco`, `head`, then `upper`, whose reset
reads the other two (which lower-body library to start from, where the neck starts).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import torch
from mjlab.managers.command_manager import CommandTerm, CommandTermCfg

from cwi.datasets.upper import Split
from cwi.env.reference import UpperReference
from cwi.env.resets import DataResetCfg, DataResetWriter
from cwi.env.sampling import AdaptiveFrameSampler
from cwi.robots import get_robot
from cwi.robots.spec import CommandRanges

if TYPE_CHECKING:
  from mjlab.entity import Entity
  from mjlab.envs import ManagerBasedRlEnv

LOCO_COMMAND = "loco"
HEAD_COMMAND = "head"
UPPER_COMMAND = "upper"
GOAL_FIELDS = ("lin_vel_x", "lin_vel_y", "ang_vel_z", "base_height")
ZERO_VELOCITY_SHARE = 0.25
"""Ours (the paper does not give the share of standing / squatting goals)."""


def sample_locomotion_goals(
  num: int,
  ranges: CommandRanges,
  zero_velocity_share: float,
  generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
  """(num, 4) goals uniform over the command box, and (num,) bool "velocity is zero" flags.

  A `zero_velocity_share` of the goals (drawn independently per goal) gets zero velocity: those
  environments stand or squat, tracking only the height, and are scored by the squat
  discriminator; the others by the walk discriminator.
  """
  if not 0.0 <= zero_velocity_share <= 1.0:
    raise ValueError(f"zero_velocity_share must be in [0, 1], got {zero_velocity_share}")
  box = torch.tensor([getattr(ranges, f) for f in GOAL_FIELDS], dtype=torch.float32)
  unit = torch.rand(num, len(GOAL_FIELDS), generator=generator)
  goals = box[:, 0] + unit * (box[:, 1] - box[:, 0])
  standing = torch.rand(num, generator=generator) < zero_velocity_share
  goals[standing, :3] = 0.0
  return goals, standing


class LocomotionCommand(CommandTerm):
  """g_l = [v_x, v_y, yaw rate, base height] (N, 4), uniform over the robot's command box, with a
  share of zero-velocity goals (stand / squat); `zero_velocity` (N,) flags those."""

  cfg: LocomotionCommandCfg

  def __init__(self, cfg: LocomotionCommandCfg, env: ManagerBasedRlEnv) -> None:
    super().__init__(cfg, env)
    self.spec = get_robot(cfg.robot)
    self.goal = torch.zeros(self.num_envs, 4, device=self.device)
    self.zero_velocity = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)

  @property
  def command(self) -> torch.Tensor:
    return self.goal

  def _update_metrics(self) -> None:
    pass  # Tracking errors are metrics terms (cwi.env.mdp), logged as Episode_Metrics/*.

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
  zero_velocity_share: float = ZERO_VELOCITY_SHARE
  resampling_time_range: tuple[float, float] = (4.0, 8.0)

  def build(self, env: ManagerBasedRlEnv) -> LocomotionCommand:
    return LocomotionCommand(self, env)


class HeadCommand(CommandTerm):
  """Neck joint targets (N, len(head_joints)), uniform within the joints' soft range, drawn at
  episode start (the paper: sampled within the mechanical range, tracked by its own term)."""

  cfg: HeadCommandCfg

  def __init__(self, cfg: HeadCommandCfg, env: ManagerBasedRlEnv) -> None:
    super().__init__(cfg, env)
    spec = get_robot(cfg.robot)
    if not spec.has_head:
      raise ValueError(f"robot '{spec.name}' has no head joints; leave the head command out")
    self.robot: Entity = env.scene[cfg.entity_name]
    ids, _ = self.robot.find_joints(spec.head_joints, preserve_order=True)
    self.joint_ids = torch.tensor(ids, device=self.device)
    limits = self.robot.data.soft_joint_pos_limits[0, self.joint_ids]
    self.low, self.high = limits[:, 0].clone(), limits[:, 1].clone()
    self.target = torch.zeros(self.num_envs, len(ids), device=self.device)

  @property
  def command(self) -> torch.Tensor:
    return self.target

  def _update_metrics(self) -> None:
    pass

  def _resample_command(self, env_ids: torch.Tensor) -> None:
    unit = torch.rand(len(env_ids), len(self.joint_ids), device=self.device)
    self.target[env_ids] = self.low + unit * (self.high - self.low)

  def _update_command(self, env_ids: torch.Tensor | None) -> None:
    del env_ids


@dataclass(kw_only=True)
class HeadCommandCfg(CommandTermCfg):
  robot: str
  entity_name: str = "robot"
  # Drawn at episode start only.
  resampling_time_range: tuple[float, float] = (1.0e9, 1.0e9)

  def build(self, env: ManagerBasedRlEnv) -> HeadCommand:
    return HeadCommand(self, env)


class UpperReferenceCommand(CommandTerm):
  """Per env a global frame index into the M_u train split: drawn at reset, advanced one frame per
  env step, redrawn (without moving the robot) when its clip ends.

  `command` is the teacher's reference m_u at the current frame, in the base frame: q_u (17), K_u
  link positions (K x 3), 6-D orientations (K x 6), keypoints (K x 9) and the two hand keypoint
  triples (18). `ref` holds the same frame feature by feature.

  Its reset also starts the episode from the data (`DataResetWriter`): the robot's lower body
  from an M_l frame (squat library for zero-velocity goals, walk otherwise), the upper body from
  the drawn M_u frame, the neck at the head command.
  """

  cfg: UpperReferenceCommandCfg

  def __init__(self, cfg: UpperReferenceCommandCfg, env: ManagerBasedRlEnv) -> None:
    super().__init__(cfg, env)
    from cwi.env.data import library_paths, resolve_dataset

    self.dataset = resolve_dataset(cfg.dataset, cfg.robot)
    upper = library_paths(self.dataset)["upper"]
    self.reference = UpperReference(upper, cfg.split, device=self.device)
    fps = 1.0 / env.step_dt
    if not torch.allclose(self.reference.fps, torch.tensor(fps, device=self.device), rtol=1e-4):
      raise ValueError(
        f"{self.dataset}: clips at {self.reference.fps.unique().tolist()} fps, the env steps at "
        f"{fps} Hz; the reference advances one frame per env step"
      )
    self.sampler = AdaptiveFrameSampler(self.reference.clip_offsets, fps, device=self.device)
    self.frame = self.sampler.sample(self.num_envs, adaptive=False)
    self.ref: dict[str, torch.Tensor] = self.reference.frames(self.frame)
    self.writer = (
      DataResetWriter(env, cfg.robot, self.dataset, cfg.reset) if cfg.reset is not None else None
    )

  @property
  def command(self) -> torch.Tensor:
    n = self.num_envs
    return torch.cat(
      [
        self.ref["joint_pos"],
        self.ref["body_pos"].reshape(n, -1),
        self.ref["body_rot6d"].reshape(n, -1),
        self.ref["body_keypoints"].reshape(n, -1),
        self.ref["hand_keypoints"].reshape(n, -1),
      ],
      dim=-1,
    )

  @property
  def hand_keypoints(self) -> torch.Tensor:
    """(N, 18) the student's reference: the two hand keypoint triples in the base frame."""
    return self.ref["hand_keypoints"].reshape(self.num_envs, -1)

  @property
  def joint_pos(self) -> torch.Tensor:
    """(N, 17) upper joint targets (the student_joint comparison variant's extra input)."""
    return self.ref["joint_pos"]

  def reset(self, env_ids: torch.Tensor | slice | None) -> dict[str, float]:
    if self.cfg.adaptive and isinstance(env_ids, torch.Tensor):
      # Failures (not time-outs) count against the bin where the episode ended; the termination
      # manager is reset after the commands, so `terminated` still holds this episode's value.
      failed = env_ids[self._env.termination_manager.terminated[env_ids]]
      self.sampler.record_failures(self.frame[failed])
    extras = super().reset(env_ids)
    if self.writer is not None:
      ids = _as_ids(env_ids, self.num_envs, self.device)
      terms = self._env.command_manager.active_terms
      loco: LocomotionCommand = self._env.command_manager.get_term(LOCO_COMMAND)
      head = (
        self._env.command_manager.get_term(HEAD_COMMAND).command[ids]
        if HEAD_COMMAND in terms
        else None
      )
      self.writer.write(
        ids,
        loco.zero_velocity[ids],
        self.ref["joint_pos"][ids],
        self.ref["joint_vel"][ids],
        head,
      )
    return extras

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
  robot: str
  dataset: str = ""
  """A CWI dataset folder (`cwi dataset build`); "" uses the robot's synthetic dataset."""
  split: Split = "train"
  adaptive: bool = False
  """Adaptive start frames (failure-weighted bins); False draws uniformly over all frames."""
  reset: DataResetCfg | None = field(default_factory=DataResetCfg)
  """How episodes start from the data; None leaves the robot where the reset events put it."""
  # Only resets draw a start frame; clip ends are handled per step.
  resampling_time_range: tuple[float, float] = (1.0e9, 1.0e9)

  def build(self, env: ManagerBasedRlEnv) -> UpperReferenceCommand:
    return UpperReferenceCommand(self, env)


def _as_ids(env_ids: torch.Tensor | slice | None, n: int, device: torch.device) -> torch.Tensor:
  if isinstance(env_ids, torch.Tensor):
    return env_ids
  return torch.arange(n, device=device)[env_ids if env_ids is not None else slice(None)]
