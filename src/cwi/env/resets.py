"""Episode starts from the motion data (paper Sec. III; docs/env.md, D3).

A reset env gets its lower body (joints, base height, base roll and pitch, base linear and angular
velocity) from a frame of M_l, from the squat library when its locomotion goal has zero velocity
and from the walk library otherwise, and its upper body from the M_u frame its reference starts
at; the neck starts at the head command. The base is put over the env origin with a random yaw
(every M_l feature is expressed in the heading frame, so any yaw is as valid as the recorded one)
and the state is perturbed within configurable ranges.

An episode whose goal follows its reference clip (HOVER*'s, `LocomotionCommandCfg.source`)
starts from that clip's lower body instead (`clip_start_fields`): its legs, base height and
heading-frame v_x, v_y and yaw rate, with an upright base (M_u keeps no base roll or pitch).

The frame is drawn with at least `AMP_WINDOW - 1` predecessors in its clip, and those are kept in
`amp_history`: the AMP window of the new episode starts as the expert window that led to the
start state (`cwi.env.amp.AmpWindow` reads it), not as zeros or a repeated frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from mjlab.utils.lab_api.math import matrix_from_euler, quat_from_matrix

from cwi.datasets.lower import AMP_WINDOW, KINDS, UPRIGHT_ROT6D, LowerBodyLibrary
from cwi.env.reference import rot6d_to_matrix_torch
from cwi.robots import get_robot

if TYPE_CHECKING:
  from mjlab.entity import Entity
  from mjlab.envs import ManagerBasedRlEnv


@dataclass(kw_only=True)
class DataResetCfg:
  """Ranges of the uniform perturbations added to the data's start state (ours; the paper says
  only that the state is initialised from the motion data and randomised)."""

  yaw_range: tuple[float, float] = (-math.pi, math.pi)
  joint_pos_noise_rad: float = 0.02
  base_lin_vel_noise: float = 0.1
  """m/s on each axis."""
  base_ang_vel_noise: float = 0.1
  """rad/s on each axis."""
  walk_start_candidates: int = 1
  """A walk start is, of this many frames of the walk library drawn uniformly, the one whose base
  (v_x, v_y) is nearest the goal's (ours; the paper does not say): 1 draws one uniformly. More
  matter for a library of walks in several directions (`cwi dataset propose --any-direction`),
  where a uniform frame may walk backward under a forward goal."""


def clip_start_fields(
  base_state: torch.Tensor, lower_joint_pos: torch.Tensor, lower_joint_vel: torch.Tensor
) -> dict[str, torch.Tensor]:
  """A start state in `LowerBodyLibrary.reset_frames`' fields from an M_u frame's `base_state`
  (n, 4: height, v_x, v_y, yaw rate) and leg angles and velocities (n, L): upright base, no
  vertical velocity (the clip's roll, pitch and v_z are not in M_u)."""
  height, vx, vy, yaw_rate = base_state.unbind(-1)
  zero = torch.zeros_like(vx)
  upright = torch.tensor(UPRIGHT_ROT6D, dtype=torch.float32, device=base_state.device)
  return {
    "base_height": height,
    "base_rot6d": upright.expand(len(height), -1).clone(),
    "base_lin_vel": torch.stack([vx, vy, zero], dim=-1),
    "base_ang_vel": torch.stack([zero, zero, yaw_rate], dim=-1),
    "joint_pos": lower_joint_pos,
    "joint_vel": lower_joint_vel,
  }


class LowerStartFrames:
  """One M_l library on the device: the start-state fields of every frame, its stacked AMP
  features, and the frames that may start an episode (those with a full AMP window behind them)."""

  def __init__(self, path: Path, device: torch.device) -> None:
    lib = LowerBodyLibrary(path)
    self.kind = lib.kind
    every = np.arange(lib.num_frames)
    self.fields = {
      name: torch.as_tensor(value, dtype=torch.float32, device=device)
      for name, value in lib.reset_frames(every).items()
    }
    self.stacked = torch.as_tensor(np.ascontiguousarray(lib.stacked()), device=device)
    starts = lib.window_starts(AMP_WINDOW)
    if len(starts) == 0:
      raise ValueError(f"{path}: no clip has {AMP_WINDOW} frames; episodes cannot start from it")
    # A start frame is the last frame of an AMP window.
    self.start_frames = torch.as_tensor(starts + AMP_WINDOW - 1, device=device)
    self._history = torch.arange(-(AMP_WINDOW - 1), 0, device=device)

  def sample(self, n: int) -> torch.Tensor:
    pick = torch.randint(0, len(self.start_frames), (n,), device=self.start_frames.device)
    return self.start_frames[pick]

  def sample_near(self, goal_velocity: torch.Tensor, candidates: int) -> torch.Tensor:
    """(n,) start frames: of `candidates` drawn uniformly per row, the one whose base (v_x, v_y)
    is nearest the row of `goal_velocity` (n, 2; heading frame)."""
    n = len(goal_velocity)
    drawn = self.sample(n * candidates).view(n, candidates)
    velocity = self.fields["base_lin_vel"][drawn][..., :2]
    nearest = (velocity - goal_velocity[:, None]).norm(dim=-1).argmin(dim=-1)
    return drawn[torch.arange(n, device=drawn.device), nearest]

  def history(self, frames: torch.Tensor) -> torch.Tensor:
    """(n, AMP_WINDOW - 1, D) the stacked features of the frames before each of `frames`."""
    return self.stacked[frames[:, None] + self._history[None]]


class DataResetWriter:
  """Writes the start state of reset envs into the sim (before mjlab's post-reset forward)."""

  def __init__(self, env: ManagerBasedRlEnv, robot: str, dataset: Path, cfg: DataResetCfg) -> None:
    from cwi.env.data import library_paths

    if not (isinstance(cfg.walk_start_candidates, int) and cfg.walk_start_candidates >= 1):
      raise ValueError(
        f"DataResetCfg.walk_start_candidates: {cfg.walk_start_candidates!r}, expected an integer "
        ">= 1 (1 draws a walk frame uniformly)"
      )
    self.cfg = cfg
    self.env = env
    self.spec = get_robot(robot)
    self.robot: Entity = env.scene["robot"]
    self.device = torch.device(env.device)
    paths = library_paths(dataset)
    self.libraries = {kind: LowerStartFrames(paths[kind], self.device) for kind in KINDS}

    def ids(names: tuple[str, ...]) -> torch.Tensor:
      found, _ = self.robot.find_joints(names, preserve_order=True)
      return torch.tensor(found, dtype=torch.long, device=self.device)

    self.lower_ids = ids(self.spec.lower_joints)
    self.upper_ids = ids(self.spec.upper_joints)
    self.head_ids = ids(self.spec.head_joints) if self.spec.has_head else None
    dim = self.libraries["walk"].stacked.shape[1]
    self.amp_history = torch.zeros(env.num_envs, AMP_WINDOW - 1, dim, device=self.device)
    """(N, AMP_WINDOW - 1, D) the expert frames before each env's start frame."""
    self.has_history = torch.zeros(env.num_envs, dtype=torch.bool, device=self.device)
    """Whether `amp_history` holds the frames of the env's current episode start."""
    self.start_kind = torch.zeros(env.num_envs, dtype=torch.long, device=self.device)
    """Index into KINDS of the library each env started from."""
    self.start_frame = torch.zeros(env.num_envs, dtype=torch.long, device=self.device)
    self.from_clip = torch.zeros(env.num_envs, dtype=torch.bool, device=self.device)
    """Whether the env's lower body started from its reference clip (not from M_l)."""

  def write(
    self,
    env_ids: torch.Tensor,
    zero_velocity: torch.Tensor,
    upper_joint_pos: torch.Tensor,
    upper_joint_vel: torch.Tensor,
    head_target: torch.Tensor | None,
    from_clip: torch.Tensor | None = None,
    clip_start: dict[str, torch.Tensor] | None = None,
    goal_velocity: torch.Tensor | None = None,
  ) -> None:
    """Start envs `env_ids`: `zero_velocity` (n,) picks the squat library, the upper joints come
    from the reference frame, the neck (if any) from `head_target` (n, H); the rows flagged in
    `from_clip` (n,) take their lower body from `clip_start` (`clip_start_fields`) instead. With
    `walk_start_candidates` > 1, walk starts are matched to `goal_velocity` (n, 2), needed then."""
    if self.cfg.walk_start_candidates > 1 and goal_velocity is None:
      raise ValueError("DataResetWriter.write: walk_start_candidates > 1 needs goal_velocity")
    n = len(env_ids)
    if n == 0:
      return
    kinds = zero_velocity.long()  # KINDS == ("walk", "squat")
    frames = torch.zeros(n, dtype=torch.long, device=self.device)
    gathered: dict[str, torch.Tensor] = {}
    for k, kind in enumerate(KINDS):
      rows = (kinds == k).nonzero().flatten()
      if len(rows) == 0:
        continue
      lib = self.libraries[kind]
      if kind == "walk" and goal_velocity is not None and self.cfg.walk_start_candidates > 1:
        f = lib.sample_near(goal_velocity[rows].to(self.device), self.cfg.walk_start_candidates)
      else:
        f = lib.sample(len(rows))
      frames[rows] = f
      self.amp_history[env_ids[rows]] = lib.history(f)
      for name, value in lib.fields.items():
        if name not in gathered:
          gathered[name] = torch.zeros(n, *value.shape[1:], device=self.device)
        gathered[name][rows] = value[f]
    clip_rows = torch.zeros(n, dtype=torch.bool, device=self.device)
    if from_clip is not None:
      if clip_start is None:
        raise ValueError("DataResetWriter.write: from_clip needs clip_start")
      clip_rows = from_clip.to(self.device)
      for name, value in clip_start.items():
        rows = clip_rows.view(-1, *([1] * (value.dim() - 1)))
        gathered[name] = torch.where(rows, value.to(self.device), gathered[name])
    # A clip start has no expert AMP window behind it.
    self.has_history[env_ids] = ~clip_rows
    self.from_clip[env_ids] = clip_rows
    self.start_kind[env_ids] = kinds
    self.start_frame[env_ids] = frames
    self._write_root(env_ids, gathered)
    self._write_joints(env_ids, gathered, upper_joint_pos, upper_joint_vel, head_target)

  def _write_root(self, env_ids: torch.Tensor, s: dict[str, torch.Tensor]) -> None:
    cfg, n = self.cfg, len(env_ids)
    yaw = _uniform(n, *cfg.yaw_range, device=self.device)
    zero = torch.zeros_like(yaw)
    yaw_rot = matrix_from_euler(torch.stack([zero, zero, yaw], -1), "XYZ")  # Rz(yaw), exactly
    base_rot = yaw_rot @ rot6d_to_matrix_torch(s["base_rot6d"])
    lin_vel = s["base_lin_vel"] + _uniform((n, 3), -1.0, 1.0, self.device) * cfg.base_lin_vel_noise
    ang_vel = s["base_ang_vel"] + _uniform((n, 3), -1.0, 1.0, self.device) * cfg.base_ang_vel_noise
    pos = self.env.scene.env_origins[env_ids].clone()
    pos[:, 2] += s["base_height"]
    root = torch.cat(
      [
        pos,
        quat_from_matrix(base_rot),
        (yaw_rot @ lin_vel[..., None])[..., 0],
        (yaw_rot @ ang_vel[..., None])[..., 0],
      ],
      dim=-1,
    )
    self.robot.write_root_state_to_sim(root, env_ids=env_ids)

  def _write_joints(
    self,
    env_ids: torch.Tensor,
    s: dict[str, torch.Tensor],
    upper_joint_pos: torch.Tensor,
    upper_joint_vel: torch.Tensor,
    head_target: torch.Tensor | None,
  ) -> None:
    data = self.robot.data
    pos = data.default_joint_pos[env_ids].clone()
    vel = torch.zeros_like(pos)
    pos[:, self.lower_ids] = s["joint_pos"]
    vel[:, self.lower_ids] = s["joint_vel"]
    pos[:, self.upper_ids] = upper_joint_pos
    vel[:, self.upper_ids] = upper_joint_vel
    if self.head_ids is not None and head_target is not None:
      pos[:, self.head_ids] = head_target
    noise = self.cfg.joint_pos_noise_rad
    pos += _uniform(pos.shape, -noise, noise, self.device)
    limits = data.soft_joint_pos_limits[env_ids]
    pos = torch.clamp(pos, limits[..., 0], limits[..., 1])
    self.robot.write_joint_state_to_sim(pos, vel, env_ids=env_ids)


def _uniform(
  shape: int | tuple[int, ...], low: float, high: float, device: torch.device
) -> torch.Tensor:
  shape = (shape,) if isinstance(shape, int) else tuple(shape)
  return low + torch.rand(shape, device=device) * (high - low)
