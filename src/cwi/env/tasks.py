"""The CWI tasks in mjlab's registry: `Cwi-Teacher-<Robot>`, `Cwi-Student-<Robot>` (deployable:
hand keypoints only) and `Cwi-Student-<Robot>-Joint` (comparison: plus the 17 upper joint
references), for Oli and G1.

Imported by mjlab itself through the `mjlab.tasks` entry point (so `mjlab train|play` list them)
and by `cwi`; registering twice is a no-op. The dataset is the cfg field
`commands["upper"].dataset` (`--env.commands.upper.dataset DIR` under mjlab's CLI); "" uses the
robot's synthetic dataset, built and cached on first use.
"""

from __future__ import annotations

from mjlab.rl import RslRlOnPolicyRunnerCfg
from mjlab.tasks.registry import list_tasks, register_mjlab_task

from cwi.env.cfg import ACTOR_GROUP, VARIANTS, Variant, make_env_cfg

ROBOT_TASK_NAMES = {"oli": "Oli", "g1": "G1"}
PLAY_NUM_ENVS = 16


def task_id(robot: str, variant: Variant) -> str:
  name = ROBOT_TASK_NAMES.get(robot, robot)
  return {
    "teacher": f"Cwi-Teacher-{name}",
    "student": f"Cwi-Student-{name}",
    "student_joint": f"Cwi-Student-{name}-Joint",
  }[variant]


def cwi_task_ids() -> list[str]:
  return [task_id(r, v) for r in ROBOT_TASK_NAMES for v in VARIANTS]


def parse_task_id(task: str) -> tuple[str, Variant]:
  """(robot, variant) of a CWI task id; a ValueError lists the known ids otherwise."""
  for robot in ROBOT_TASK_NAMES:
    for variant in VARIANTS:
      if task_id(robot, variant) == task:
        return robot, variant
  raise ValueError(f"unknown CWI task '{task}'; known: {', '.join(cwi_task_ids())}")


def rl_cfg(robot: str, variant: Variant) -> RslRlOnPolicyRunnerCfg:
  """The CWI learner (multi-critic PPO with dual AMP; `cwi.learning`) on the variant's actor
  group. A student task trains with RL only unless a teacher is given
  (`--agent.algorithm.teacher-checkpoint`, with the BC schedule below)."""
  from cwi.learning.bc import BcSchedule
  from cwi.learning.config import cwi_runner_cfg

  cfg = cwi_runner_cfg(ACTOR_GROUP[variant], task_id(robot, variant).lower())
  if variant != "teacher":
    cfg.algorithm.bc = BcSchedule(kind="linear", start=1.0, end=0.1, end_iter=1000)
  return cfg


def register() -> None:
  known = set(list_tasks())
  for robot in ROBOT_TASK_NAMES:
    for variant in VARIANTS:
      tid = task_id(robot, variant)
      if tid in known:
        continue
      register_mjlab_task(
        task_id=tid,
        env_cfg=make_env_cfg(robot, variant),
        play_env_cfg=make_env_cfg(robot, variant, num_envs=PLAY_NUM_ENVS, play=True),
        rl_cfg=rl_cfg(robot, variant),
      )


register()
