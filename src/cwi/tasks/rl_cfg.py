"""The CWI tasks' learner cfgs (what mjlab's registry holds as a task's `rl_cfg`): mjlab's runner
cfg with CWI's learner (`cwi.learning.config.CwiPpoAlgorithmCfg`) on a variant's actor group;
network sizes and PPO constants as mjlab's G1 velocity task (the paper gives none)."""

from __future__ import annotations

from mjlab.rl import RslRlModelCfg, RslRlOnPolicyRunnerCfg

from cwi.learning.bc import BcSchedule
from cwi.learning.config import CwiPpoAlgorithmCfg
from cwi.tasks.ids import ACTOR_GROUP, Variant, task_id

STUDENT_BC = BcSchedule(kind="linear", start=1.0, end=0.1, end_iter=1000)
"""A student task's lambda(it) when a teacher is given (ours: the paper gives no schedule)."""


def cwi_runner_cfg(
  actor_group: str, experiment_name: str, algorithm: CwiPpoAlgorithmCfg | None = None
) -> RslRlOnPolicyRunnerCfg:
  """mjlab's runner cfg with the CWI learner, `actor_group` as the policy's input and the
  privileged `critic` group for the critic heads; network sizes and PPO constants as mjlab's G1
  velocity task (the paper gives none)."""
  return RslRlOnPolicyRunnerCfg(
    obs_groups={"actor": (actor_group,), "critic": ("critic",), "teacher": ("teacher",)},
    actor=RslRlModelCfg(
      hidden_dims=(512, 256, 128),
      obs_normalization=True,
      distribution_cfg={
        "class_name": "GaussianDistribution",
        "init_std": 1.0,
        "std_type": "scalar",
      },
    ),
    critic=RslRlModelCfg(hidden_dims=(512, 256, 128), obs_normalization=True),
    algorithm=algorithm or CwiPpoAlgorithmCfg(entropy_coef=0.01),
    experiment_name=experiment_name,
    logger="tensorboard",
    save_interval=50,
    num_steps_per_env=24,
    max_iterations=30_000,
  )


def rl_cfg(robot: str, variant: Variant) -> RslRlOnPolicyRunnerCfg:
  """The CWI learner (multi-critic PPO with dual AMP; `cwi.learning`) on the variant's actor
  group. A student task trains with RL only unless a teacher is given
  (`--agent.algorithm.teacher-checkpoint`, with the BC schedule `STUDENT_BC`)."""
  algorithm = CwiPpoAlgorithmCfg(entropy_coef=0.01)
  if variant != "teacher":
    algorithm.bc = STUDENT_BC
  return cwi_runner_cfg(ACTOR_GROUP[variant], task_id(robot, variant).lower(), algorithm)
