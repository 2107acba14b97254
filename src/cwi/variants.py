"""Every method of the paper's studies as data: what `cwi train --method NAME` changes.

The ablations (Tab. II) differ from the full method in one switch each and share everything else
(observations, reward terms and weights, PD gains). The baselines of the comparison (Fig. 4) bring
their own structure through the `configure_env` / `configure_agent` hooks: HOVER* and HOMIE* in
`cwi.baselines`, FALCON*'s dual-agent learner in `cwi.learning.dual_agent`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Any, TypedDict

from cwi.learning.bc import BcSchedule
from cwi.learning.options import (
  AmpMode,
  Distillation,
  StudentVariant,
  TrainOptions,
  UpperReference,
)


@dataclass(frozen=True)
class StageSwitches:
  """What a method fixes in one training stage: the `TrainOptions` fields it sets; None leaves a
  field as the run's options have it. Run options (robot, sizes, logging) are never switches."""

  amp: AmpMode | None = None
  single_critic: bool | None = None
  distillation: Distillation | None = None
  bc: BcSchedule | None = None
  variant: StudentVariant | None = None
  upper_reference: UpperReference | None = None

  def apply(self, options: TrainOptions, method: str) -> TrainOptions:
    """`options` with these switches set. A user flag that contradicts one (a value other than
    both the switch's and the option's default) is an error naming both; a flag left at its
    default counts as not given."""
    defaults = TrainOptions()
    changes: dict[str, Any] = {}
    for f in fields(self):
      value = getattr(self, f.name)
      if value is None:
        continue
      given = getattr(options, f.name)
      if given != value and given != getattr(defaults, f.name):
        flag = "--" + f.name.replace("_", "-")
        raise ValueError(
          f"{flag} {given!r} contradicts --method {method}, which trains its {options.stage} "
          f"with {f.name} = {value!r}; leave {flag} out (or pick another method)"
        )
      changes[f.name] = value
    return replace(options, **changes)


@dataclass(frozen=True)
class Method:
  name: str
  description: str
  teacher: StageSwitches = field(default_factory=StageSwitches)
  """The teacher stage's switches (unused by a single-stage method)."""
  student: StageSwitches = field(default_factory=StageSwitches)
  """The student stage's switches."""
  two_stage: bool = True
  """False: one policy trained directly on the student interface (no teacher)."""
  implemented: bool = True
  missing: str = ""
  """For a method not implemented yet: what it needs."""
  locomotion_comparable: bool = True
  """False for no-distill (the paper marks its locomotion metrics as not comparable)."""
  configure_env: Callable[[Any, str, bool], None] | None = None
  """`(env_cfg, stage, training)`: the method's changes to the task's env cfg, in place; called by
  `cwi train` (training=True) and by `cwi eval` (training=False: the same actions and observations,
  the shared evaluation protocol otherwise)."""
  configure_agent: Callable[[dict, str], None] | None = None
  """`(runner_cfg, stage)`: the method's changes to the runner's dict cfg, in place."""


DUAL_AGENT_PPO = "cwi.learning.dual_agent:DualAgentPPO"


def _lazy(module: str, function: str) -> Callable[..., None]:
  """`module.function`, imported when first called (a baseline's module pulls in the env cfg,
  which listing the methods does not need)."""

  def call(*args: Any) -> None:
    getattr(importlib.import_module(module), function)(*args)

  return call


class _Hooks(TypedDict):
  """`Method`'s hook fields, as keywords (typed, so that `**` does not match its other fields)."""

  configure_env: Callable[[Any, str, bool], None]
  configure_agent: Callable[[dict, str], None]


def _module_hooks(module: str) -> _Hooks:
  """`configure_env` / `configure_agent` of a baseline's module (imported when first called)."""
  return {
    "configure_env": _lazy(module, "configure_env"),
    "configure_agent": _lazy(module, "configure_agent"),
  }


def _use_learner(runner_cfg: dict, class_name: str) -> None:
  runner_cfg["algorithm"]["class_name"] = class_name


METHODS: dict[str, Method] = {
  m.name: m
  for m in (
    Method("cwi", "full CWI: multi-critic PPO, dual AMP, teacher-student distillation"),
    Method(
      "no-mc",
      "w/o MC: one critic on the summed rewards",
      teacher=StageSwitches(single_critic=True),
      student=StageSwitches(single_critic=True),
    ),
    Method(
      "no-distill",
      "w/o distill: one policy trained with RL directly on the student interface",
      student=StageSwitches(distillation="rl"),
      two_stage=False,
      locomotion_comparable=False,
    ),
    Method(
      "single-amp",
      "Single AMP: one discriminator over the pooled walk and squat clips",
      teacher=StageSwitches(amp="single"),
      student=StageSwitches(amp="single"),
    ),
    Method(
      "no-amp",
      "w/o AMP: no style reward, no discriminators",
      teacher=StageSwitches(amp="none"),
      student=StageSwitches(amp="none"),
    ),
    Method(
      "no-amass-up",
      "w/o AMASS-up: upper body trained on random joint targets (as HOMIE), evaluated on M_u",
      # HOMIE's targets: its action-ratio curriculum (cwi.baselines.homie), not uniform draws.
      teacher=StageSwitches(upper_reference="random_joints"),
      student=StageSwitches(upper_reference="random_joints"),
      configure_env=_lazy("cwi.baselines.homie", "configure_random_upper_env"),
    ),
    Method(
      "hover",
      "HOVER*: full-body imitation teacher, DAgger student with command masking",
      # cwi.baselines.hover: one critic, no AMP (HOVER has neither); the student is pure BC
      # (DAgger, action MSE) at a constant lambda = 1.
      teacher=StageSwitches(amp="none", single_critic=True),
      student=StageSwitches(
        amp="none",
        single_critic=True,
        distillation="bc",
        bc=BcSchedule(kind="constant", start=1.0),
      ),
      **_module_hooks("cwi.baselines.hover"),
    ),
    Method(
      "falcon",
      "FALCON*: two PPO agents (lower / upper body) trained jointly, single stage",
      # Both agents on the deployable interface (proprioceptive history, both goals), privileged
      # critics; FALCON has no style prior (no AMP) and its force curriculum is left out.
      student=StageSwitches(distillation="rl", amp="none"),
      two_stage=False,
      configure_agent=lambda cfg, stage: _use_learner(cfg, DUAL_AGENT_PPO),
    ),
    Method(
      "homie",
      "HOMIE*: RL lower body, PD upper body with curricula and mirror augmentation",
      # One PPO policy (one critic, no AMP) on the joint interface, trained on curriculum random
      # upper targets; the env and learner changes are cwi.baselines.homie's.
      student=StageSwitches(
        distillation="rl",
        amp="none",
        single_critic=True,
        variant="joint",
        upper_reference="random_joints",
      ),
      two_stage=False,
      **_module_hooks("cwi.baselines.homie"),
    ),
  )
}


def method(name: str) -> Method:
  if name not in METHODS:
    raise ValueError(f"unknown method '{name}'; known: {', '.join(METHODS)}")
  m = METHODS[name]
  if not m.implemented:
    raise NotImplementedError(f"method '{name}' is not implemented yet: it needs {m.missing}")
  return m


def stage_of_variant(variant: str) -> str:
  """The training stage a task variant belongs to: teacher, or student (student, student_joint)."""
  return "teacher" if variant == "teacher" else "student"


def configure_env(name: str, env_cfg: Any, stage: str, training: bool) -> None:
  """Method `name`'s env changes for `stage`, if it has any."""
  hook = method(name).configure_env
  if hook is not None:
    hook(env_cfg, stage, training)


def configure_agent(name: str, runner_cfg: dict, stage: str) -> None:
  """Method `name`'s learner changes for `stage`, if it has any."""
  hook = method(name).configure_agent
  if hook is not None:
    hook(runner_cfg, stage)


def stage_options(name: str, options: TrainOptions) -> TrainOptions:
  """`options` with method `name`'s overrides for its stage applied."""
  m = method(name)
  if options.stage == "teacher" and not m.two_stage:
    raise ValueError(f"method '{name}' has no teacher stage: train it with `cwi train student`")
  switches = m.teacher if options.stage == "teacher" else m.student
  return switches.apply(options, name)
