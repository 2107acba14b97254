"""The CWI tasks in mjlab's registry: `Cwi-Teacher-<Robot>`, `Cwi-Student-<Robot>` (deployable:
hand keypoints only) and `Cwi-Student-<Robot>-Joint` (comparison: plus the 17 upper joint
references), for Oli and G1.

Imported by mjlab itself through the `mjlab.tasks` entry point (`cwi.mjlab_tasks`, so `mjlab
train|play` list them) and by whatever in `cwi` reads mjlab's registry (`registered_env_cfg`,
`registered_rl_cfg`); registering twice is a no-op. The ids are `cwi.tasks.ids`, the cfgs
`cwi.tasks.env_cfg` and `cwi.tasks.rl_cfg`. The dataset is the cfg field
`commands["upper"].dataset` (`--env.commands.upper.dataset DIR` under mjlab's CLI); "" uses the
robot's synthetic dataset, built and cached on first use.
"""

from __future__ import annotations

from mjlab.envs import ManagerBasedRlEnvCfg
from mjlab.rl import RslRlOnPolicyRunnerCfg
from mjlab.tasks.registry import list_tasks, load_env_cfg, load_rl_cfg, register_mjlab_task

from cwi.tasks.env_cfg import VARIANTS, make_env_cfg
from cwi.tasks.ids import ROBOT_TASK_NAMES, task_id
from cwi.tasks.rl_cfg import rl_cfg

PLAY_NUM_ENVS = 16


def registered_env_cfg(task: str, play: bool = False) -> ManagerBasedRlEnvCfg:
  """mjlab's registered env cfg of `task` (a copy; `play`: its play cfg), once the CWI tasks are
  registered (importing this module registers them)."""
  return load_env_cfg(task, play=play)


def registered_rl_cfg(task: str) -> RslRlOnPolicyRunnerCfg:
  """mjlab's registered learner cfg of `task` (a copy), once the CWI tasks are registered."""
  cfg = load_rl_cfg(task)
  if not isinstance(cfg, RslRlOnPolicyRunnerCfg):  # mjlab's registry types it as its base class.
    raise TypeError(f"task {task}: its rl cfg is a {type(cfg).__name__}, not an on-policy one")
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
