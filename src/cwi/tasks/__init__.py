"""The CWI tasks, as mjlab's `tasks/` has them: above the MDP (`cwi.env`) and the learner
(`cwi.learning`), which import nothing from here.

`ids`: the task ids (`Cwi-Teacher-Oli`, ...), light; `env_cfg`: `make_env_cfg(robot, variant)`,
the env cfg of any robot with a `RobotSpec` (the robots differ only by their spec, so there is one
factory rather than a folder per robot); `rl_cfg`: the learner (runner) cfg of each task;
`registry`: the tasks in mjlab's registry (importing it registers them).
"""
