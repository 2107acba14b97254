"""The CWI environment on mjlab (issue 4; design in docs/env.md). Landed so far: the paper's reward
kernels and their grouping (`rewards`), the locomotion-goal sampler (`commands`), adaptive
start-frame sampling over M_u (`sampling`), the synthetic default dataset and expert AMP windows
(`data`), M_u on the device (`reference`) and a first teacher env cfg (`teacher`: commands,
teacher/critic observations, task rewards, terminations); the AMP lower-body state both the env and
M_l use is `cwi.features.lower_body_state`."""
