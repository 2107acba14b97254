"""CWI's learning pieces as pure, batched torch functions and small modules.

`advantages`: per-group GAE, normalisation and weighted sum (multi-critic, Sec. III-C);
`discriminator`: the LSGAN-GP discriminators, replay buffers and the routed style reward (dual AMP);
`bc`: the action-matching BC term and its lambda schedule (distillation, Sec. III-D).
"""
