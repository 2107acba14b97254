"""CWI's learner (paper Sec. III-C/D) on rsl_rl (design: docs/learning.md).

`mc_ppo.MultiCriticPPO`: the rsl_rl algorithm class (multi-critic PPO, AMP style column, BC);
`build`: its construction from the runner cfg; `config`: the cfg dataclasses; `storage`: the
grouped rollout storage; `advantages`: per-group GAE, normalisation and weighted sum;
`discriminator`: the LSGAN-GP discriminators, replay buffers and the routed style reward;
`bc`: the BC term and its lambda schedule; `train`: `cwi train`.
"""
