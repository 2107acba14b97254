"""Configuration of CWI's learner, as dataclasses mjlab's runner turns into rsl_rl's dict cfg
(`asdict`): `CwiPpoAlgorithmCfg` extends mjlab's PPO cfg with the multi-critic, AMP and BC fields
and names `MultiCriticPPO` as the algorithm class. A task's runner cfg (network sizes, PPO
constants) is task configuration: `cwi.tasks.rl_cfg`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from mjlab.rl import RslRlPpoAlgorithmCfg

from cwi.env.rewards import REWARD_GROUPS
from cwi.learning.bc import BcSchedule
from cwi.learning.options import AmpMode, TeacherDiscriminators

STYLE_GROUP = "style"
"""The reward group the discriminators fill (the env leaves its column at zero)."""
AMP_OBS = "amp"
"""The observation group of the discriminators' lower-body window."""
AMP_COND_OBS = "amp_cond"
"""The observation group of the discriminators' routing flag (zero velocity command)."""
TEACHER_OBS_SET = "teacher"
"""The observation set the frozen teacher acts on in distillation."""


def active_reward_groups(groups: tuple[str, ...] | list[str], amp_mode: str) -> tuple[str, ...]:
  """The groups of `groups` that carry a reward under `amp_mode`: the value heads a learner has.

  The style group has a reward only from a discriminator, so it is dropped when AMP is off (a
  head fitted to a zero reward would add its value error, normalised to unit variance, to the
  advantage). With AMP on, a missing style group is an error: the discriminators' reward would
  have nowhere to go. Idempotent, so `cwi train`'s cfg and the learner's build agree."""
  groups = tuple(groups)
  if amp_mode == "none":
    return tuple(g for g in groups if g != STYLE_GROUP)
  if STYLE_GROUP not in groups:
    raise ValueError(
      f"algorithm.reward_groups {list(groups)}: AMP mode '{amp_mode}' needs a '{STYLE_GROUP}' "
      "group for the discriminators' reward (or set algorithm.amp.mode to 'none')"
    )
  return groups


@dataclass
class AmpCfg:
  """The discriminators (ours where the paper is silent: sizes, rates, buffer)."""

  mode: AmpMode = "dual"
  """dual: D_walk and D_squat (the paper); single: one over pooled clips; none: no style reward."""
  grad_penalty_weight: float = 10.0
  """w_gp of Eq. 4 (the penalty is w_gp / 2 x E||grad D||^2 on expert windows)."""
  learning_rate: float = 1.0e-4
  hidden_dims: tuple[int, ...] = (1024, 512)
  replay_capacity: int = 200_000
  """Policy windows kept per discriminator."""
  update_steps: int = 2
  """Discriminator steps per PPO update."""
  batch_size: int = 4096
  """Expert and policy windows per discriminator step."""
  teacher_discriminators: TeacherDiscriminators = "frozen"
  """Student only: its discriminators start as the teacher's (weights and normalisers); frozen
  keeps them so (the paper's L_RL "uses the teacher's reward"), fine-tune trains them on against
  the student's own windows (docs/learning.md)."""

  @classmethod
  def from_dict(cls, values: Mapping[str, Any] | None) -> AmpCfg:
    """rsl_rl's `algorithm.amp` dict, typed (None or a missing key: the defaults); an unknown key
    is an error naming it (a misspelt override would otherwise be ignored)."""
    values = dict(values or {})
    unknown = sorted(set(values) - {f.name for f in fields(cls)})
    if unknown:
      raise ValueError(f"algorithm.amp: unknown field(s) {unknown}")
    if "hidden_dims" in values:
      values["hidden_dims"] = tuple(int(d) for d in values["hidden_dims"])
    for name, kind in _AMP_NUMBERS.items():
      if name in values:
        values[name] = kind(values[name])
    return cls(**values)


_AMP_NUMBERS: dict[str, type] = {
  "grad_penalty_weight": float,
  "learning_rate": float,
  "replay_capacity": int,
  "update_steps": int,
  "batch_size": int,
}


@dataclass
class CwiLearnerCfg:
  """CWI's fields of the algorithm cfg (multi-critic, AMP, BC), with their defaults: the one place
  they are given. rsl_rl hands the learner a dict; `from_dict` parses it into this, once, and the
  build and the algorithm read only the typed cfg."""

  reward_groups: tuple[str, ...] = REWARD_GROUPS
  """The value heads' groups, in head order: the env's groups that carry rewards, i.e. without
  style when AMP is off (`active_reward_groups`, applied by `cwi train` and by the build)."""
  advantage_weights: tuple[float, ...] | None = None
  """w_i of A = sum_i w_i A_i; None: all 1 (the paper gives no weights)."""
  single_critic: bool = False
  """Sum the groups before GAE, one value head (the "w/o MC" ablation)."""
  style_weight: float = 2.0
  """Tab. I's AMP weight."""
  amp: AmpCfg = field(default_factory=AmpCfg)
  teacher_checkpoint: str | None = None
  """A teacher run's checkpoint: turns on distillation (the student tasks)."""
  bc: BcSchedule | None = None
  """lambda(it) of the BC term; set together with teacher_checkpoint."""
  rl_coef: float = 1.0
  """Weight of L_RL; 0 with a BC schedule is pure BC."""
  reference_bc: float = 0.0
  """Teacher only: lambda of a BC term on the upper-body action means toward the actions whose
  joint targets are q_u^ref (`cwi.learning.reference_bc`; the CPU recipe's curriculum, not the
  paper's); 0 is off."""

  @classmethod
  def from_dict(cls, algorithm: Mapping[str, Any]) -> CwiLearnerCfg:
    """The CWI fields of rsl_rl's `algorithm` dict (the others are PPO's), typed; a missing or
    None field takes its default (None stays None where it is a value: advantage weights, teacher
    checkpoint, BC schedule)."""
    values = {k: algorithm[k] for k in CWI_FIELDS if k in algorithm}
    if values.get("reward_groups") is None:
      values.pop("reward_groups", None)
    else:
      values["reward_groups"] = tuple(values["reward_groups"])
    if values.get("advantage_weights") is not None:
      values["advantage_weights"] = tuple(float(w) for w in values["advantage_weights"])
    values["amp"] = AmpCfg.from_dict(values.get("amp"))
    bc = values.get("bc")
    if isinstance(bc, Mapping):
      values["bc"] = BcSchedule(**bc)
    for name, kind in (
      ("single_critic", bool),
      ("style_weight", float),
      ("rl_coef", float),
      ("reference_bc", float),
    ):
      if values.get(name) is None:
        values.pop(name, None)
      else:
        values[name] = kind(values[name])
    return cls(**values)


CWI_FIELDS = tuple(f.name for f in fields(CwiLearnerCfg))
"""The keys of rsl_rl's algorithm dict that are CWI's (not PPO's constructor arguments)."""


@dataclass
class CwiPpoAlgorithmCfg(CwiLearnerCfg, RslRlPpoAlgorithmCfg):
  """mjlab's PPO cfg with CWI's fields (`CwiLearnerCfg`, after PPO's in `asdict`) and
  `MultiCriticPPO` as the algorithm class."""

  class_name: str = "cwi.learning.mc_ppo:MultiCriticPPO"
