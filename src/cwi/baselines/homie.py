"""HOMIE* (Ben et al. 2025, re-implemented as in the CWI paper's comparison, Sec. IV-B): RL for the
lower body, PD control for the upper body, on CWI's shared observations, reward terms and weights
and PD gains.

What the CWI paper fixes, and how it is built here:

- RL lower body, PD upper body: the policy's actions are the lower joints only (12 for Oli, as
  HOMIE's policy acts on the legs); the waist, arms and neck are driven every physics step to
  their commanded targets by the same PD actuators (`CommandedJointTargets`: the upper
  reference's joints and the head command). The policy never moves the upper body; it observes
  it (joint states, the upper joint reference, the hand keypoints: the `student_joint` group).
- upper-body action-ratio curriculum with reward-triggered ramp-up (`HomieUpperTargets`,
  `upper_ratio_curriculum`): every joint's target is q0 + s (limit - q0) toward a random one of
  its two soft limits, s = r u, u ~ U(0, 1), r from an exponential truncated to [0, 1] of rate
  20 (1 - 0.99 c) (c = 0: targets next to q0; c = 1: nearly uniform r). The curriculum ratio c
  starts at 0 and rises by 0.05 (capped at 1) when, once per episode length, the reset envs'
  mean velocity-tracking reward exceeds 0.8 of its maximum (HOMIE's rule, on CWI's `lin_vel_xy`
  term). The ratio lives on the upper command's target sampler, in the env.
- 1 s target resampling with interpolation: CWI's `RandomUpperTargets`, with the curriculum's
  sampling of the targets. The w/o AMASS-up ablation trains on the same curriculum targets
  (`configure_random_upper_env`: the paper's "random targets as in HOMIE").
- knee/height-coupled squat reward (`knee_height_coupling`, HOMIE's weight -0.75, loco group):
  |h - h_cmd| x sum_knees |k - 0.5|, k the knee angle in [0, 1] over its soft range: while the
  height is off, knees away from mid-range cost, so the legs bend to squat and straighten to
  stand. 1/3 of the goals are forced into squat mode at every resample
  (`LocomotionCommandCfg.forced_squat_share`): zero velocity, a height uniform between the
  command box's bottom and the standing height.
- mirror augmentation with a symmetry loss on actor and critic outputs: rsl_rl's `Symmetry`
  extension (`cwi.baselines.symmetry.mirror_augmentation`; data augmentation and the actor's
  mirror loss, coefficient 1.0 as HOMIE's `symmetry_scale`), plus the critic's half in
  `MultiCriticPPO` (V of a mirrored state = V of the state, same coefficient).
- per-hand mass randomization: HOMIE's payload range (-0.1, 0.3) kg on each hand body,
  independently (`cwi.env.randomization.hand_payload_event`), on whenever the run randomises
  physics.

What the paper leaves open, and what is chosen here:

- stages: HOMIE is single-stage. HOMIE* is one policy trained with RL directly on the joint
  interface of the comparison (`Cwi-Student-<Robot>-Joint`: proprioceptive history, both goals,
  upper joint reference and hand keypoints), with the privileged `critic` group as its critic;
  no teacher, no BC. `cwi eval` then evaluates it with the shared protocol, its upper body PD-
  driven to the held-out M_u references (no curriculum there: the full reference).
- learner: HOMIE's PPO has one critic and no motion prior: single critic, no AMP (the CWI learner
  with those switches, so logging and checkpoints are shared).
- HOMIE's own reward set, command box and gains are not used (the paper unifies them); only the
  squat term above is added. The curriculum's state is saved in every checkpoint and restored by
  `--resume`.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, runtime_checkable

import torch
from mjlab.managers.action_manager import ActionTerm, ActionTermCfg
from mjlab.managers.curriculum_manager import CurriculumTermCfg
from mjlab.managers.scene_entity_config import SceneEntityCfg

from cwi.baselines.symmetry import MIRROR_AUGMENTATION
from cwi.env import mdp
from cwi.env.commands import (
  HEAD_COMMAND,
  LOCO_COMMAND,
  UPPER_COMMAND,
  LocomotionCommandCfg,
  UpperReferenceCommand,
  UpperReferenceCommandCfg,
)
from cwi.env.grouped import GroupedRewardTermCfg
from cwi.env.random_reference import RandomUpperTargets
from cwi.env.randomization import HAND_PAYLOAD_KG, hand_payload_event
from cwi.robots import get_robot

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv, ManagerBasedRlEnvCfg

UPPER_PD_ACTION = "upper_pd"
KNEE_HEIGHT_TERM = "homie_knee_height"
"""A locomotion-group term (declared where it is added, below)."""
KNEE_HEIGHT_WEIGHT = -0.75
"""HOMIE's `deviation_knee_joint` weight."""
FORCED_SQUAT_SHARE = 1.0 / 3.0
CURRICULUM_TERM = "upper_action_ratio"
CURRICULUM_REWARD = "lin_vel_xy"
CURRICULUM_THRESHOLD = 0.8
"""Ramp up when the mean tracking reward is above this fraction of its maximum (HOMIE's 0.8)."""
CURRICULUM_STEP = 0.05
RATIO_RATE = 20.0
"""Rate of the truncated exponential of the per-joint range ratio at curriculum ratio 0."""
SYMMETRY_COEF = 1.0
"""HOMIE's `symmetry_scale`."""


# The upper-body targets and their curriculum.


def sample_range_ratio(
  shape: tuple[int, ...], ratio: float, generator: torch.Generator | None = None
) -> torch.Tensor:
  """s in [0, 1] per joint: r u, u ~ U(0, 1), r ~ exponential of rate 20 (1 - 0.99 ratio)
  truncated to [0, 1] (inverse CDF): concentrated at 0 for ratio 0, nearly uniform for 1."""
  rate = RATIO_RATE * (1.0 - 0.99 * min(max(ratio, 0.0), 1.0))
  u = torch.rand(shape, generator=generator)
  r = -torch.log1p(-u * (1.0 - torch.exp(torch.tensor(-rate)))) / rate
  return r * torch.rand(shape, generator=generator)


def curriculum_targets(
  q0: torch.Tensor,
  low: torch.Tensor,
  high: torch.Tensor,
  n: int,
  ratio: float,
  generator: torch.Generator | None = None,
) -> torch.Tensor:
  """(n, J) targets q0 + s (limit - q0), toward the lower or upper limit with equal odds."""
  s = sample_range_ratio((n, len(q0)), ratio, generator).to(q0.device)
  up = (torch.rand(n, len(q0), generator=generator) < 0.5).to(q0.device)
  return q0 + s * (torch.where(up, high, low) - q0)


class HomieUpperTargets(RandomUpperTargets):
  """`RandomUpperTargets` (1 s targets, interpolated, with their FK) whose targets follow the
  action-ratio curriculum; `ratio` is the curriculum's state, `last_check` its last update step."""

  def __init__(self, *args: Any, ratio: float = 0.0, **kwargs: Any) -> None:
    self.ratio = ratio  # Read by the first samples drawn in the base class's constructor.
    self.last_check = 0
    super().__init__(*args, **kwargs)

  def _sample(self, n: int) -> torch.Tensor:
    return curriculum_targets(self.fk.upper_q0, self.low, self.high, n, self.ratio)


class HomieUpperReferenceCommand(UpperReferenceCommand):
  """The upper reference on `HomieUpperTargets` (source "random_joints")."""

  def __init__(self, cfg: HomieUpperReferenceCommandCfg, env: ManagerBasedRlEnv) -> None:
    super().__init__(cfg, env)
    if self.random_targets is None:
      raise ValueError("HOMIE*'s upper targets need commands['upper'].source = 'random_joints'")
    limits = torch.stack([self.random_targets.low, self.random_targets.high], dim=-1)
    # The same sampler under its own type: the base class declares RandomUpperTargets | None.
    self.curriculum = HomieUpperTargets(
      cfg.robot, limits, env.step_dt, self.num_envs, self.device, ratio=cfg.initial_ratio
    )
    self.random_targets = self.curriculum
    self.ref = self._frames()

  def state_dict(self) -> dict[str, float]:
    """What a checkpoint keeps of this term, so `cwi train --resume` goes on with the
    curriculum where it was (`cwi.learning.runner.CwiRunner`)."""
    return {"ratio": self.curriculum.ratio, "last_check": self.curriculum.last_check}

  def load_state_dict(self, state: dict[str, float]) -> None:
    self.curriculum.ratio = float(state["ratio"])
    self.curriculum.last_check = int(state["last_check"])


@dataclass(kw_only=True)
class HomieUpperReferenceCommandCfg(UpperReferenceCommandCfg):
  initial_ratio: float = 0.0
  """HOMIE's `init_upper_ratio`."""

  def build(self, env: ManagerBasedRlEnv) -> HomieUpperReferenceCommand:
    return HomieUpperReferenceCommand(self, env)


def ramp_up(
  ratio: float,
  reward_fraction: float,
  threshold: float = CURRICULUM_THRESHOLD,
  step: float = CURRICULUM_STEP,
) -> float:
  """The next curriculum ratio: +step (capped at 1) when the reward fraction is above threshold."""
  return min(ratio + step, 1.0) if reward_fraction > threshold else ratio


@runtime_checkable
class CurriculumState(Protocol):
  """What the curriculum term reads and moves on the upper command's sampler
  (`HomieUpperTargets`)."""

  ratio: float
  last_check: int


def upper_ratio_curriculum(
  env: ManagerBasedRlEnv,
  env_ids: torch.Tensor | slice,
  reward_term: str = CURRICULUM_REWARD,
  threshold: float = CURRICULUM_THRESHOLD,
  step: float = CURRICULUM_STEP,
) -> torch.Tensor:
  """Curriculum term: once per episode length, `ramp_up` on the envs resetting now, their
  episodes' mean `reward_term` per second over its weight (1 = perfect tracking throughout a full
  episode; an early fall counts as zero for the rest). Returns the ratio (logged)."""
  targets = getattr(env.command_manager.get_term(UPPER_COMMAND), "random_targets", None)
  if not isinstance(targets, CurriculumState):
    raise TypeError(
      "HOMIE*'s curriculum needs commands['upper'] on HOMIE's targets "
      f"(HomieUpperReferenceCommandCfg), got {type(targets).__name__}"
    )
  sums = env.reward_manager._episode_sums[reward_term][env_ids]
  if env.common_step_counter - targets.last_check >= env.max_episode_length and sums.numel() > 0:
    targets.last_check = env.common_step_counter
    weight = env.reward_manager.get_term_cfg(reward_term).weight
    fraction = float(sums.mean()) / env.max_episode_length_s / weight
    targets.ratio = ramp_up(targets.ratio, fraction, threshold, step)
  return torch.tensor(targets.ratio)


# PD-controlled upper body.


def _command(env: ManagerBasedRlEnv, name: str) -> torch.Tensor:
  value = env.command_manager.get_command(name)
  if value is None:
    raise TypeError(f"HOMIE* needs the command {name!r}; the env has no command manager")
  return value


class CommandedJointTargets(ActionTerm):
  """An action term without policy input: every physics step the upper joints' position targets
  are the upper reference's joints and the neck's the head command (PD by the shared actuators)."""

  cfg: CommandedJointTargetsCfg

  def __init__(self, cfg: CommandedJointTargetsCfg, env: ManagerBasedRlEnv) -> None:
    super().__init__(cfg, env)
    spec = get_robot(cfg.robot)
    ids, _ = self._entity.find_joints(spec.upper_joints + spec.head_joints, preserve_order=True)
    self.joint_ids = torch.tensor(ids, device=self.device)
    self.has_head = spec.has_head
    self._raw = torch.zeros(self.num_envs, 0, device=self.device)

  @property
  def action_dim(self) -> int:
    return 0

  @property
  def raw_action(self) -> torch.Tensor:
    return self._raw

  def process_actions(self, actions: torch.Tensor) -> None:
    del actions  # Nothing comes from the policy.

  def apply_actions(self) -> None:
    commands = self._env.command_manager
    upper = commands.get_term(UPPER_COMMAND)
    if not isinstance(upper, UpperReferenceCommand):
      raise TypeError(
        f"the upper PD targets need an UpperReferenceCommand, got {type(upper).__name__}"
      )
    targets = upper.joint_pos
    if self.has_head:
      targets = torch.cat([targets, _command(self._env, HEAD_COMMAND)], dim=-1)
    # As mjlab's joint position action: the encoder's bias is taken off every target.
    bias = self._entity.data.encoder_bias[:, self.joint_ids]
    self._entity.set_joint_position_target(targets - bias, joint_ids=self.joint_ids)


@dataclass(kw_only=True)
class CommandedJointTargetsCfg(ActionTermCfg):
  robot: str
  entity_name: str = "robot"

  def build(self, env: ManagerBasedRlEnv) -> CommandedJointTargets:
    return CommandedJointTargets(self, env)


# The squat reward.


def knee_height_penalty(knee_unit: torch.Tensor, height_error: torch.Tensor) -> torch.Tensor:
  """(N,) |h - h_cmd| x sum_knees |k - 0.5|, knees (N, K) in [0, 1] over their range."""
  return (knee_unit - 0.5).abs().sum(dim=-1) * height_error.abs()


def knee_height_coupling(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  robot = env.scene[asset_cfg.name]
  q = robot.data.joint_pos[:, asset_cfg.joint_ids]
  limits = robot.data.soft_joint_pos_limits[:, asset_cfg.joint_ids]
  knee = (q - limits[..., 0]) / (limits[..., 1] - limits[..., 0])
  goal = _command(env, LOCO_COMMAND)
  return knee_height_penalty(knee, mdp.base_height(env, robot) - goal[:, 3])


# The method's hooks (`cwi.variants`).


_Cfg = TypeVar("_Cfg")


def _cfg(env_cfg: ManagerBasedRlEnvCfg, name: str, kind: type[_Cfg]) -> _Cfg:
  """The task's command cfg `name`, checked to be the CWI cfg HOMIE* changes."""
  cfg = env_cfg.commands[name]
  if not isinstance(cfg, kind):
    raise TypeError(
      f"HOMIE* needs commands[{name!r}] to be a {kind.__name__}, got {type(cfg).__name__}"
    )
  return cfg


def use_curriculum_targets(env_cfg: ManagerBasedRlEnvCfg) -> None:
  """In place: the upper reference on HOMIE's curriculum random targets (`HomieUpperTargets`,
  source "random_joints") and the reward-triggered ramp-up term that widens them."""
  upper = env_cfg.commands[UPPER_COMMAND]
  fields = {f.name: getattr(upper, f.name) for f in dataclasses.fields(upper) if f.init}
  env_cfg.commands[UPPER_COMMAND] = HomieUpperReferenceCommandCfg(
    **{**fields, "source": "random_joints"}
  )
  env_cfg.curriculum[CURRICULUM_TERM] = CurriculumTermCfg(func=upper_ratio_curriculum)


def configure_random_upper_env(env_cfg: ManagerBasedRlEnvCfg, stage: str, training: bool) -> None:
  """The w/o AMASS-up ablation's env (both stages): in training, HOMIE's curriculum targets
  instead of M_u ("randomly sampled upper-body joint targets as in HOMIE"); everything else is
  CWI's (its actions, rewards and learner). Evaluation replays M_u as for every method."""
  del stage
  if training:
    use_curriculum_targets(env_cfg)


def configure_env(env_cfg: ManagerBasedRlEnvCfg, stage: str, training: bool) -> None:
  """HOMIE*'s env, in place: the PD upper body (always, so `cwi eval` drives the upper body the
  same way); for training also its targets and curriculum, forced squats, the squat reward and
  the hand payloads."""
  del stage  # Single stage.
  spec = get_robot(_cfg(env_cfg, UPPER_COMMAND, UpperReferenceCommandCfg).robot)
  # The shared action (same scales and offsets), on the lower joints only.
  env_cfg.actions["joint_pos"] = dataclasses.replace(
    env_cfg.actions["joint_pos"],
    actuator_names=spec.lower_joints,
    scale={re.escape(j): spec.joint(j).action_scale for j in spec.lower_joints},
  )
  env_cfg.actions[UPPER_PD_ACTION] = CommandedJointTargetsCfg(robot=spec.name)
  if not training:
    return
  use_curriculum_targets(env_cfg)
  _cfg(env_cfg, LOCO_COMMAND, LocomotionCommandCfg).forced_squat_share = FORCED_SQUAT_SHARE
  knees = tuple(j for j in spec.lower_joints if "knee" in j)
  env_cfg.rewards[KNEE_HEIGHT_TERM] = GroupedRewardTermCfg(
    func=knee_height_coupling,
    weight=KNEE_HEIGHT_WEIGHT,
    group="loco",
    params={"asset_cfg": SceneEntityCfg("robot", joint_names=knees, preserve_order=True)},
  )
  # Physics randomisation is on when the run has startup DR events (`cwi train` without
  # --no-randomization); the payloads go with it.
  if any(e.mode == "startup" for e in env_cfg.events.values()):
    env_cfg.events["hand_payload"] = hand_payload_event(spec, HAND_PAYLOAD_KG)


def configure_agent(runner_cfg: dict, stage: str) -> None:
  """Mirror augmentation and the symmetry loss (rsl_rl's `Symmetry` extension)."""
  del stage
  runner_cfg["algorithm"]["symmetry_cfg"] = {
    "data_augmentation_func": MIRROR_AUGMENTATION,
    "use_data_augmentation": True,
    "use_mirror_loss": True,
    "mirror_loss_coeff": SYMMETRY_COEF,
  }
