"""The CWI commands (paper Sec. III): the locomotion goal g_l, the head command (robots with a neck)
and the upper-body reference from M_u, which also starts every episode from the motion data.

Command order in the cfg matters (docs/env.md, D3): `loco`, `head`, then `upper`, whose reset
reads the other two (which lower-body library to start from, where the neck starts).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, TypeVar, get_args

import torch
from mjlab.managers.command_manager import CommandTerm, CommandTermCfg
from mjlab.utils.lab_api.math import matrix_from_quat

from cwi.datasets.upper import Split
from cwi.env.reference import DEVICE_FEATURES, UpperReference
from cwi.env.resets import DataResetCfg, DataResetWriter, clip_start_fields
from cwi.env.sampling import AdaptiveFrameSampler
from cwi.robots import get_robot
from cwi.robots.spec import CommandRanges

if TYPE_CHECKING:
  import viser
  from mjlab.entity import Entity
  from mjlab.envs import ManagerBasedRlEnv
  from mjlab.viewer.debug_visualizer import DebugVisualizer

  from cwi.env.random_reference import RandomUpperTargets

LOCO_COMMAND = "loco"
HEAD_COMMAND = "head"
UPPER_COMMAND = "upper"
GOAL_FIELDS = ("lin_vel_x", "lin_vel_y", "ang_vel_z", "base_height")
ZERO_VELOCITY_SHARE = 0.25
"""Ours (the paper does not give the share of standing / squatting goals)."""
REFERENCE_STANDING_SPEED = 0.1
"""A goal taken from a reference clip counts as zero-velocity (stand / squat) when |v_x|, |v_y|
(m/s) and |yaw rate| (rad/s) are all below this (ours: mocap is never exactly still)."""

# Viewer-only (GUI controls and debug drawing); none of this runs in training.
RANDOM_CLIP = "(random)"
"""The clip dropdown's entry for the normal sampling of start frames."""
ZERO_VELOCITY_TOL = 1e-3
"""Slider velocities this close to 0 count as 0 (a float slider rarely lands exactly on it)."""
REFERENCE_COLOR = (1.0, 0.45, 0.1, 0.9)
"""The reference (commanded) in the debug drawing; the robot's actual state is `ROBOT_COLOR`."""
ROBOT_COLOR = (0.1, 0.55, 1.0, 0.9)
HAND_SPHERE_RADIUS = 0.02
LINK_SPHERE_RADIUS = 0.012
HEIGHT_SPHERE_RADIUS = 0.03
ARROW_Z_OFFSET = 0.2
"""Velocity arrows start this far above the base (m) so they are not hidden inside the robot."""
ARROW_SCALE = 0.5
"""Arrow length (m) per m/s."""


_Term = TypeVar("_Term", bound=CommandTerm)


def command_term(env: ManagerBasedRlEnv, name: str, kind: type[_Term]) -> _Term:
  """The env's command term `name`, checked to be a `kind` (mjlab types it as the base class, or
  None without a command manager); a clear error instead of an attribute error later."""
  term = env.command_manager.get_term(name)
  if not isinstance(term, kind):
    raise TypeError(f"commands[{name!r}] must be a {kind.__name__}, got {type(term).__name__}")
  return term


_Cfg = TypeVar("_Cfg", bound=CommandTermCfg)


def command_cfg(commands: Mapping[str, CommandTermCfg], name: str, kind: type[_Cfg]) -> _Cfg:
  """An env cfg's command term cfg `name`, checked to be a `kind` (to set its own fields)."""
  cfg = commands.get(name)
  if not isinstance(cfg, kind):
    raise TypeError(f"commands[{name!r}] must be a {kind.__name__}, got {type(cfg).__name__}")
  return cfg


def command_tensor(env: ManagerBasedRlEnv, name: str) -> torch.Tensor:
  """The env's command `name` (mjlab types it Optional: None without a command manager)."""
  value = env.command_manager.get_command(name)
  if value is None:
    raise TypeError(f"the command {name!r} is missing: the env has no command manager")
  return value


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


def force_squat_goals(
  goals: torch.Tensor,
  standing: torch.Tensor,
  share: float,
  height_range: tuple[float, float],
  generator: torch.Generator | None = None,
) -> None:
  """In place: a `share` of the goals (drawn independently per goal) become squat goals, zero
  velocity and a base height uniform in `height_range`, flagged in `standing` (HOMIE*'s 1/3 of
  the environments forced into squat mode at every resample)."""
  if not 0.0 <= share <= 1.0:
    raise ValueError(f"forced squat share must be in [0, 1], got {share}")
  low, high = height_range
  squat = torch.rand(len(goals), generator=generator) < share
  goals[squat, :3] = 0.0
  goals[squat, 3] = low + torch.rand(int(squat.sum()), generator=generator) * (high - low)
  standing |= squat


@dataclass
class ManualControls:
  """A command's viewer controls: an Enable checkbox and one slider per command component, and the
  viewer's selected env. Read by the term's `compute` on the sim thread."""

  enabled: Any
  """viser.GuiCheckboxHandle (or anything with a bool `value`)."""
  sliders: list[Any]
  """viser.GuiSliderHandle each (anything with a float `value`)."""
  get_env_idx: Callable[[], int]

  def values(self) -> list[float] | None:
    """The slider values when enabled, else None (the sampled command stays)."""
    return [float(s.value) for s in self.sliders] if self.enabled.value else None


SliderSpec = tuple[str, float, float, float, float]
"""(label, min, max, initial value, step) of one viewer slider."""


def add_manual_controls(
  server: viser.ViserServer,
  title: str,
  sliders: Sequence[SliderSpec],
  get_env_idx: Callable[[], int],
) -> ManualControls:
  with server.gui.add_folder(title.capitalize()):
    enabled = server.gui.add_checkbox("Enable", initial_value=False)
    handles = [
      server.gui.add_slider(
        label, min=lo, max=hi, step=step, initial_value=min(max(initial, lo), hi)
      )
      for label, lo, hi, initial, step in sliders
    ]
  return ManualControls(enabled, handles, get_env_idx)


def _env_ids(
  visualizer: DebugVisualizer, num_envs: int, device: str | torch.device
) -> torch.Tensor:
  return torch.tensor(list(visualizer.get_env_indices(num_envs)), dtype=torch.long, device=device)


def base_to_world(
  pos_w: torch.Tensor, quat_w: torch.Tensor, points_b: torch.Tensor
) -> torch.Tensor:
  """(n, ..., 3) base-frame points in the world: p_w = base_pos + R_base p_b, for (n, 3) base
  positions and (n, 4) base quaternions (w, x, y, z)."""
  rot = matrix_from_quat(quat_w)
  flat = points_b.reshape(len(points_b), -1, 3)
  world = pos_w[:, None] + torch.einsum("nij,nkj->nki", rot, flat)
  return world.reshape(points_b.shape)


class LocomotionCommand(CommandTerm):
  """g_l = [v_x, v_y, yaw rate, base height] (N, 4), uniform over the robot's command box, with a
  share of zero-velocity goals (stand / squat); `zero_velocity` (N,) flags those.

  With `source="reference"` the goal is instead the base state of the upper reference's current
  frame, clamped to the command box: read whenever the goal is read, so it is the frame of this
  very step whatever order the commands update in. With `source="mixed"` (HOVER*'s training) a
  `reference_share` of the episodes (drawn per episode) follow the reference, the others get box
  goals; `follows_reference` (N,) flags the former, and those episodes start from the clip's own
  lower body (`UpperReferenceCommand.reset`)."""

  cfg: LocomotionCommandCfg

  def __init__(self, cfg: LocomotionCommandCfg, env: ManagerBasedRlEnv) -> None:
    super().__init__(cfg, env)
    if cfg.source not in ("uniform", "reference", "mixed"):
      raise ValueError(
        f"LocomotionCommandCfg.source must be 'uniform', 'reference' or 'mixed', got {cfg.source!r}"
      )
    if not 0.0 <= cfg.reference_share <= 1.0:
      raise ValueError(
        f"LocomotionCommandCfg.reference_share must be in [0, 1], got {cfg.reference_share}"
      )
    self.spec = get_robot(cfg.robot)
    self.goal = torch.zeros(self.num_envs, 4, device=self.device)
    self.zero_velocity = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
    self.follows_reference = torch.full(
      (self.num_envs,), cfg.source == "reference", dtype=torch.bool, device=self.device
    )
    """(N,) whether the env's goal is its upper reference clip's base motion this episode."""
    self._box = torch.tensor(
      [getattr(self.spec.command_ranges, f) for f in GOAL_FIELDS], device=self.device
    )

  @property
  def command(self) -> torch.Tensor:
    if self.cfg.source != "uniform":
      self._follow_reference()
    return self.goal

  @property
  def zero_velocity(self) -> torch.Tensor:
    if self.cfg.source != "uniform":
      self._follow_reference()
    return self._zero_velocity

  @zero_velocity.setter
  def zero_velocity(self, value: torch.Tensor) -> None:
    self._zero_velocity = value

  def _follow_reference(self) -> None:
    """goal := the reference frame's [v_x, v_y, yaw rate, height] in the box, in place, for the
    envs that follow the reference."""
    upper = command_term(self._env, UPPER_COMMAND, UpperReferenceCommand)
    if "base_state" not in upper.ref:
      raise ValueError(
        "LocomotionCommandCfg.source='reference' needs the base state of the upper reference: "
        "set UpperReferenceCommandCfg.full_body=True"
      )
    height, vx, vy, yaw_rate = upper.ref["base_state"].unbind(-1)
    goal = torch.stack([vx, vy, yaw_rate, height], dim=-1)
    goal = torch.minimum(torch.maximum(goal, self._box[:, 0]), self._box[:, 1])
    standing = (goal[:, :3].abs() < REFERENCE_STANDING_SPEED).all(dim=-1)
    rows = self.follows_reference
    self.goal[:] = torch.where(rows[:, None], goal, self.goal)
    self._zero_velocity[:] = torch.where(rows, standing, self._zero_velocity)

  def reset(self, env_ids: torch.Tensor | slice | None) -> dict[str, float]:
    if self.cfg.source == "mixed":
      # Per episode, before the goals are drawn and before the upper reference's reset reads it.
      ids = _as_ids(env_ids, self.num_envs, self.device)
      draw = torch.rand(len(ids), device=self.device) < self.cfg.reference_share
      self.follows_reference[ids] = draw
    return super().reset(env_ids)

  def _update_metrics(self) -> None:
    pass  # Tracking errors are metrics terms (cwi.env.mdp), logged as Episode_Metrics/*.

  def _resample_command(self, env_ids: torch.Tensor) -> None:
    if self.cfg.source == "reference":
      return  # The reference clip sets the goal.
    # ("mixed": drawn for every env; those following the reference read the clip's instead.)
    ranges = self.spec.command_ranges
    goals, standing = sample_locomotion_goals(len(env_ids), ranges, self.cfg.zero_velocity_share)
    if self.cfg.forced_squat_share > 0.0:
      low, high = ranges.base_height
      # Squatting means below standing: heights from the box's bottom to the standing height.
      top = min(high, self.spec.standing_base_height)
      force_squat_goals(goals, standing, self.cfg.forced_squat_share, (low, top))
    self.goal[env_ids] = goals.to(self.device)
    self.zero_velocity[env_ids] = standing.to(self.device)

  def _update_command(self, env_ids: torch.Tensor | None) -> None:
    del env_ids  # The goal is constant between resamples.

  # Viewer controls.

  manual: ManualControls | None = None
  """Set by `create_gui` (the viser viewer only); None in training."""

  def create_gui(
    self,
    name: str,
    server: viser.ViserServer,
    get_env_idx: Callable[[], int],
    on_change: Callable[[], None] | None = None,
    request_action: Callable[[str, Any], None] | None = None,
  ) -> None:
    """Enable checkbox and sliders v_x, v_y, yaw rate, base height over the command box."""
    del on_change, request_action
    r = self.spec.command_ranges
    sliders: list[SliderSpec] = [
      ("v_x", *r.lin_vel_x, 0.0, 0.05),
      ("v_y", *r.lin_vel_y, 0.0, 0.05),
      ("yaw rate", *r.ang_vel_z, 0.0, 0.05),
      ("base height", *r.base_height, self.spec.standing_base_height, 0.01),
    ]
    self.manual = add_manual_controls(server, name, sliders, get_env_idx)

  def compute(self, dt: float | torch.Tensor, env_ids: torch.Tensor | None = None) -> None:
    super().compute(dt, env_ids)
    if self.manual is not None and (values := self.manual.values()) is not None:
      self.set_manual_goal(self.manual.get_env_idx(), values)

  def set_manual_goal(self, env_idx: int, values: Sequence[float]) -> None:
    """Env `env_idx`'s goal := [v_x, v_y, yaw rate, base height], clamped to the command box;
    zero velocities (within `ZERO_VELOCITY_TOL`) make it a stand / squat goal, as sampled ones."""
    box = torch.tensor(
      [getattr(self.spec.command_ranges, f) for f in GOAL_FIELDS], device=self.device
    )
    goal = torch.as_tensor(values, dtype=torch.float32, device=self.device)
    goal = torch.minimum(torch.maximum(goal, box[:, 0]), box[:, 1])
    standing = bool((goal[:3].abs() < ZERO_VELOCITY_TOL).all())
    if standing:
      goal[:3] = 0.0
    self.goal[env_idx] = goal
    self.zero_velocity[env_idx] = standing

  def _debug_vis_impl(self, visualizer: DebugVisualizer) -> None:
    """Commanded (heading frame) and actual planar velocity arrows above the base, and a marker
    at the commanded base height above the base's xy."""
    ids = _env_ids(visualizer, self.num_envs, self.device)
    if len(ids) == 0:
      return
    robot: Entity = self._env.scene["robot"]
    base = robot.data.root_link_pos_w[ids]
    heading = robot.data.heading_w[ids]
    c, s = torch.cos(heading), torch.sin(heading)
    vx, vy, height = self.goal[ids, 0], self.goal[ids, 1], self.goal[ids, 3]
    zeros = torch.zeros_like(vx)
    cmd_w = torch.stack([c * vx - s * vy, s * vx + c * vy, zeros], dim=-1)
    act_w = torch.cat([robot.data.root_link_lin_vel_w[ids, :2], zeros[:, None]], dim=-1)
    start = base + torch.tensor([0.0, 0.0, ARROW_Z_OFFSET], device=self.device)
    marker = torch.stack(
      [base[:, 0], base[:, 1], self._env.scene.env_origins[ids, 2] + height], dim=-1
    )
    start_np, marker_np = start.cpu().numpy(), marker.cpu().numpy()
    cmd_end = (start + ARROW_SCALE * cmd_w).cpu().numpy()
    act_end = (start + ARROW_SCALE * act_w).cpu().numpy()
    for i in range(len(ids)):
      visualizer.add_arrow(start_np[i], cmd_end[i], color=REFERENCE_COLOR, width=0.015)
      visualizer.add_arrow(start_np[i], act_end[i], color=ROBOT_COLOR, width=0.015)
      visualizer.add_sphere(marker_np[i], radius=HEIGHT_SPHERE_RADIUS, color=REFERENCE_COLOR)


@dataclass(kw_only=True)
class LocomotionCommandCfg(CommandTermCfg):
  robot: str
  zero_velocity_share: float = ZERO_VELOCITY_SHARE
  forced_squat_share: float = 0.0
  """A share of the goals forced into squat mode at every resample (zero velocity, a height below
  standing; `force_squat_goals`), on top of `zero_velocity_share`; HOMIE* uses 1/3."""
  source: Literal["uniform", "reference", "mixed"] = "uniform"
  """uniform: drawn in the command box (CWI); reference: the upper reference clip's own base
  motion (needs `UpperReferenceCommandCfg.full_body`); mixed: per episode one or the other,
  the reference with probability `reference_share` (HOVER*'s training)."""
  reference_share: float = 0.5
  """source="mixed": the share of episodes whose goal (and start state) is the clip's."""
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

  # Viewer controls.

  manual: ManualControls | None = None
  """Set by `create_gui` (the viser viewer only); None in training."""

  def create_gui(
    self,
    name: str,
    server: viser.ViserServer,
    get_env_idx: Callable[[], int],
    on_change: Callable[[], None] | None = None,
    request_action: Callable[[str, Any], None] | None = None,
  ) -> None:
    """Enable checkbox and one slider per neck joint over its soft range [low, high]."""
    del on_change, request_action
    names = get_robot(self.cfg.robot).head_joints
    sliders: list[SliderSpec] = [
      (joint, lo, hi, 0.0, 0.01)
      for joint, lo, hi in zip(names, self.low.tolist(), self.high.tolist(), strict=True)
    ]
    self.manual = add_manual_controls(server, name, sliders, get_env_idx)

  def compute(self, dt: float | torch.Tensor, env_ids: torch.Tensor | None = None) -> None:
    super().compute(dt, env_ids)
    if self.manual is not None and (values := self.manual.values()) is not None:
      self.set_manual_target(self.manual.get_env_idx(), values)

  def set_manual_target(self, env_idx: int, values: Sequence[float]) -> None:
    """Env `env_idx`'s neck targets := `values`, clamped to [low, high]."""
    target = torch.as_tensor(values, dtype=torch.float32, device=self.device)
    self.target[env_idx] = torch.minimum(torch.maximum(target, self.low), self.high)


@dataclass(kw_only=True)
class HeadCommandCfg(CommandTermCfg):
  robot: str
  entity_name: str = "robot"
  # Drawn at episode start only.
  resampling_time_range: tuple[float, float] = (1.0e9, 1.0e9)

  def build(self, env: ManagerBasedRlEnv) -> HeadCommand:
    return HeadCommand(self, env)


UpperSource = Literal["m_u", "random_joints", "nominal"]
"""Where the upper reference comes from (`UpperReferenceCommandCfg.source`)."""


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
    self.reference = UpperReference(upper, cfg.split, device=self.device, full_body=cfg.full_body)
    fps = 1.0 / env.step_dt
    if not torch.allclose(self.reference.fps, torch.tensor(fps, device=self.device), rtol=1e-4):
      raise ValueError(
        f"{self.dataset}: clips at {self.reference.fps.unique().tolist()} fps, the env steps at "
        f"{fps} Hz; the reference advances one frame per env step"
      )
    self.sampler = AdaptiveFrameSampler(self.reference.clip_offsets, fps, device=self.device)
    self.frame = self.sampler.sample(self.num_envs, adaptive=False)
    self.random_targets: RandomUpperTargets | None = None
    if cfg.source not in get_args(UpperSource):
      raise ValueError(
        "UpperReferenceCommandCfg.source must be 'm_u', 'random_joints' or 'nominal', "
        f"got {cfg.source!r}"
      )
    if cfg.source != "m_u":
      from cwi.env.random_reference import NominalUpperTargets, RandomUpperTargets

      robot: Entity = env.scene["robot"]
      ids, _ = robot.find_joints(get_robot(cfg.robot).upper_joints, preserve_order=True)
      limits = robot.data.soft_joint_pos_limits[0, ids]
      kind = NominalUpperTargets if cfg.source == "nominal" else RandomUpperTargets
      self.random_targets = kind(cfg.robot, limits, env.step_dt, self.num_envs, self.device)
    self.ref: dict[str, torch.Tensor] = self._frames()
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
      loco = command_term(self._env, LOCO_COMMAND, LocomotionCommand)
      head = (
        command_term(self._env, HEAD_COMMAND, HeadCommand).command[ids]
        if HEAD_COMMAND in terms
        else None
      )
      from_clip = clip_start = None
      if loco.cfg.source != "uniform":
        # Episodes that track the clip's base motion start from the clip's lower body.
        from_clip = loco.follows_reference[ids]
        clip_start = self._clip_lower_start(ids)
      self.writer.write(
        ids,
        loco.zero_velocity[ids],
        self.ref["joint_pos"][ids],
        self.ref["joint_vel"][ids],
        head,
        from_clip=from_clip,
        clip_start=clip_start,
        goal_velocity=loco.command[ids, :2],
      )
    return extras

  def _clip_lower_start(self, ids: torch.Tensor) -> dict[str, torch.Tensor]:
    """The start state of envs `ids` from their reference frame's base state and legs (the
    legs' velocity by a forward difference within the clip; 0 at its last frame)."""
    if "lower_joint_pos" not in self.ref:
      raise ValueError(
        "starting from the clip's lower body needs UpperReferenceCommandCfg.full_body=True"
      )
    frame = self.frame[ids]
    nxt, _ = self.reference.advance(frame)  # At a clip's end nxt == frame: zero velocity.
    legs = self.reference.data["lower_joint_pos"]
    q, q_next = legs[frame].float(), legs[nxt].float()
    return clip_start_fields(
      self.reference.data["base_state"][frame].float(), q, (q_next - q) / self._env.step_dt
    )

  def _update_metrics(self) -> None:
    pass

  def _frames(self) -> dict[str, torch.Tensor]:
    """The reference of every env now: its M_u frame, or its random joint targets' FK."""
    if self.random_targets is not None:
      frames = self.random_targets.frames()
      # The full-body extras (base state, legs) still follow the M_u frame.
      extras = set(self.reference.data) - set(DEVICE_FEATURES)
      return frames | {k: self.reference.data[k][self.frame].float() for k in extras}
    return self.reference.frames(self.frame)

  def _resample_command(self, env_ids: torch.Tensor) -> None:
    self.frame[env_ids] = self.sampler.sample(len(env_ids), adaptive=self.cfg.adaptive)
    if self.random_targets is not None:
      self.random_targets.reset(env_ids)
    self.ref = self._frames()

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
      if self.random_targets is not None:
        self.random_targets.advance(running)
    self.ref = self._frames()

  # Viewer controls.

  clip_controls: ClipControls | None = None
  """Set by `create_gui` (the viser viewer only); None in training."""
  _hand_site_ids: list[int] | None = None
  """Resolved on the first debug drawing (not in __init__: training never needs them)."""

  def create_gui(
    self,
    name: str,
    server: viser.ViserServer,
    get_env_idx: Callable[[], int],
    on_change: Callable[[], None] | None = None,
    request_action: Callable[[str, Any], None] | None = None,
  ) -> None:
    """A clip dropdown (the selected env plays that clip, restarting it at its end), a hold
    checkbox (freezes the frame) and a restart button."""
    del on_change, request_action
    controls = ClipControls(get_env_idx)
    options = (RANDOM_CLIP, *self.reference.clip_names)
    with server.gui.add_folder(name.capitalize()):
      clip = server.gui.add_dropdown("Clip", options=options, initial_value=RANDOM_CLIP)
      hold = server.gui.add_checkbox("Hold frame", initial_value=False)
      restart = server.gui.add_button("Restart clip")

    # The callbacks run on viser's thread: they only record the request, `compute` applies it.
    @clip.on_update
    def _(_event: object) -> None:
      controls.select(None if clip.value == RANDOM_CLIP else options.index(clip.value) - 1)

    @hold.on_update
    def _(_event: object) -> None:
      controls.hold = bool(hold.value)

    @restart.on_click
    def _(_event: object) -> None:
      controls.restart = True

    self.clip_controls = controls

  def compute(self, dt: float | torch.Tensor, env_ids: torch.Tensor | None = None) -> None:
    if self.clip_controls is None:
      super().compute(dt, env_ids)
      return
    env_idx = self.clip_controls.get_env_idx()
    previous = int(self.frame[env_idx])
    super().compute(dt, env_ids)
    self.apply_clip_controls(env_idx, previous)

  def clip_of(self, frame: int) -> int:
    """The clip (index into `reference.clip_names`) that global frame `frame` belongs to."""
    return int(torch.searchsorted(self.reference.clip_offsets, frame, right=True)) - 1

  def apply_clip_controls(self, env_idx: int, previous: int) -> None:
    """Apply the viewer's clip controls to env `env_idx`, whose frame was `previous` before this
    update: hold keeps `previous`; a requested jump or restart goes to the first frame of the
    chosen clip (or of the current one); outside the chosen clip (it ended, or the env reset)
    the frame goes back to the chosen clip's start."""
    c = self.clip_controls
    assert c is not None
    frame = previous if c.hold else int(self.frame[env_idx])
    if c.restart:
      c.restart = False
      clip = c.clip if c.clip is not None else self.clip_of(frame)
      frame = int(self.reference.clip_offsets[clip])
    elif c.clip is not None and self.clip_of(frame) != c.clip:
      frame = int(self.reference.clip_offsets[c.clip])
    if frame != int(self.frame[env_idx]):
      self.frame[env_idx] = frame
      self.ref = self._frames()

  def _debug_vis_impl(self, visualizer: DebugVisualizer) -> None:
    """Spheres at the reference hand keypoints and (smaller) K_u link positions, placed with the
    robot's current base pose, and at the robot's actual hand keypoints in `ROBOT_COLOR`."""
    ids = _env_ids(visualizer, self.num_envs, self.device)
    if len(ids) == 0:
      return
    robot: Entity = self._env.scene["robot"]
    if self._hand_site_ids is None:
      self._hand_site_ids = robot.find_sites(self.reference.hand_sites, preserve_order=True)[0]
    pos, quat = robot.data.root_link_pos_w[ids], robot.data.root_link_quat_w[ids]
    ref_hands = base_to_world(pos, quat, self.ref["hand_keypoints"][ids]).reshape(len(ids), -1, 3)
    ref_links = base_to_world(pos, quat, self.ref["body_pos"][ids])
    sites = self._hand_site_ids
    site_rot = matrix_from_quat(robot.data.site_quat_w[ids][:, sites])
    hands = robot.data.site_pos_w[ids][:, sites, None] + torch.einsum(
      "nhij,hpj->nhpi", site_rot, self.reference.hand_keypoint_offsets
    )
    groups = (
      (ref_hands, HAND_SPHERE_RADIUS, REFERENCE_COLOR),
      (ref_links, LINK_SPHERE_RADIUS, REFERENCE_COLOR),
      (hands.reshape(len(ids), -1, 3), HAND_SPHERE_RADIUS, ROBOT_COLOR),
    )
    for points, radius, color in groups:
      for center in points.reshape(-1, 3).cpu().numpy():
        visualizer.add_sphere(center, radius=radius, color=color)


@dataclass
class ClipControls:
  """The upper reference's viewer controls for the selected env (see `apply_clip_controls`)."""

  get_env_idx: Callable[[], int]
  clip: int | None = None
  """The chosen clip; None samples start frames as in training."""
  hold: bool = False
  restart: bool = False
  """A jump to the chosen (or current) clip's first frame is pending."""

  def select(self, clip: int | None) -> None:
    """Choose `clip` (None: back to sampling); choosing one jumps to its first frame."""
    self.clip = clip
    self.restart = clip is not None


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
  source: UpperSource = "m_u"
  """m_u: references from the library (CWI); random_joints: joint targets re-drawn every second
  and interpolated, with their FK as the rest of the reference (uniform here; HOMIE* and the w/o
  AMASS-up ablation swap in HOMIE's curriculum targets, `cwi.baselines.homie`; M_u is still
  loaded, for its keypoint layout and the reset writer's clip index); nominal: the nominal pose
  held (`NominalUpperTargets`), a legs-first curriculum stage."""
  full_body: bool = False
  """Also load the clip's base state and lower joint angles (`ref["base_state"]`,
  `ref["lower_joint_pos"]`): HOVER*'s full-body reference; needs a format-2 M_u."""
  # Only resets draw a start frame; clip ends are handled per step.
  resampling_time_range: tuple[float, float] = (1.0e9, 1.0e9)

  def build(self, env: ManagerBasedRlEnv) -> UpperReferenceCommand:
    return UpperReferenceCommand(self, env)


def _as_ids(
  env_ids: torch.Tensor | slice | None, n: int, device: str | torch.device
) -> torch.Tensor:
  if isinstance(env_ids, torch.Tensor):
    return env_ids
  return torch.arange(n, device=device)[env_ids if env_ids is not None else slice(None)]
