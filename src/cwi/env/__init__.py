"""The CWI environment on mjlab (design in docs/env.md).

`cfg.make_env_cfg(robot, variant, dataset)` builds a task (teacher, student, student_joint);
`tasks` registers them with mjlab as `Cwi-{Teacher,Student,Student-Joint}-{Oli,G1}`;
`grouped.CwiRlEnv` is the env class that also reports the per-group rewards. The pieces:
`commands` (locomotion goal, head command, upper-body reference), `resets` (episode starts from
M_l / M_u), `mdp` (observation, reward, termination and metric terms), `amp` (the
discriminators' lower-body window), `randomization`, `rewards` (the paper's kernels and groups),
`sampling`, `reference`, `data`.
"""
