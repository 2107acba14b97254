"""Every method of the paper's studies as data: what `cwi train --method NAME` changes.

The ablations (Tab. II) differ from the full method in one switch each and share everything else
(observations, reward terms and weights, PD gains). The baselines of the comparison (Fig. 4) bring
their own structure through the `configure_env` / `configure_agent` hooks: HOVER* and HOMIE* in
`cwi.baselines`, FALCON*'s dual-agent learner in `cwi.learning.dual_agent`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from cwi.learning.bc import BcSchedule
from cwi.learning.options import TrainOptions


@dataclass(frozen=True)
class Method:
  name: str
  description: str
  teacher: dict[str, Any] = field(default_factory=dict)
  """TrainOptions overrides of the teacher stage; None for a single-stage method."""
  student: dict[str, Any] = field(default_factory=dict)
  """TrainOptions overrides of the student stage."""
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


def _lazy(module: str, function: str) -> Callable:
  """`module.function`, imported when first called (a baseline's module pulls in the env cfg,
  which listing the methods does not need)."""

  def call(*args: Any) -> None:
    getattr(importlib.import_module(module), function)(*args)

  return call


def _module_hooks(module: str) -> dict[str, Callable]:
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
      teacher={"single_critic": True},
      student={"single_critic": True},
    ),
    Method(
      "no-distill",
      "w/o distill: one policy trained with RL directly on the student interface",
      student={"distillation": "rl"},
      two_stage=False,
      locomotion_comparable=False,
    ),
    Method(
      "single-amp",
      "Single AMP: one discriminator over the pooled walk and squat clips",
      teacher={"amp": "single"},
      student={"amp": "single"},
    ),
    Method(
      "no-amp",
      "w/o AMP: no style reward, no discriminators",
      teacher={"amp": "none"},
      student={"amp": "none"},
    ),
    Method(
      "no-amass-up",
      "w/o AMASS-up: upper body trained on random joint targets (as HOMIE), evaluated on M_u",
      # HOMIE's targets: its action-ratio curriculum (cwi.baselines.homie), not uniform draws.
      teacher={"upper_reference": "random_joints"},
      student={"upper_reference": "random_joints"},
      configure_env=_lazy("cwi.baselines.homie", "configure_random_upper_env"),
    ),
    Method(
      "hover",
      "HOVER*: full-body imitation teacher, DAgger student with command masking",
      # cwi.baselines.hover: one critic, no AMP (HOVER has neither); the student is pure BC
      # (DAgger, action MSE) at a constant lambda = 1.
      teacher={"amp": "none", "single_critic": True},
      student={
        "amp": "none",
        "single_critic": True,
        "distillation": "bc",
        "bc": BcSchedule(kind="constant", start=1.0),
      },
      **_module_hooks("cwi.baselines.hover"),
    ),
    Method(
      "falcon",
      "FALCON*: two PPO agents (lower / upper body) trained jointly, single stage",
      # Both agents on the deployable interface (proprioceptive history, both goals), privileged
      # critics; FALCON has no style prior (no AMP) and its force curriculum is left out.
      student={"distillation": "rl", "amp": "none"},
      two_stage=False,
      configure_agent=lambda cfg, stage: _use_learner(cfg, DUAL_AGENT_PPO),
    ),
    Method(
      "homie",
      "HOMIE*: RL lower body, PD upper body with curricula and mirror augmentation",
      # One PPO policy (one critic, no AMP) on the joint interface, trained on curriculum random
      # upper targets; the env and learner changes are cwi.baselines.homie's.
      student={
        "distillation": "rl",
        "amp": "none",
        "single_critic": True,
        "variant": "joint",
        "upper_reference": "random_joints",
      },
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
  overrides = m.teacher if options.stage == "teacher" else m.student
  return replace(options, **overrides)
