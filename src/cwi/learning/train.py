"""`cwi train teacher|student`: a CWI task, the multi-critic learner, logs and checkpoints.

A run lives in `<log_root>/<experiment>/<timestamp>[_<name>]/`: `params/env.yaml` and
`params/agent.yaml` (the resolved cfgs, as mjlab's train writes them), tensorboard event files
(or wandb when chosen), `model_<it>.pt` every `save_interval` iterations and at the end (written
atomically: a checkpoint is never half-written), and `summary.json` at the end. A NaN in the
observations, rewards, actions or losses stops the run with the reason; the checkpoints written
before it stay as they were.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from datetime import datetime
from pathlib import Path

import torch
from mjlab.rl import MjlabOnPolicyRunner, RslRlVecEnvWrapper
from mjlab.tasks.registry import load_rl_cfg
from mjlab.utils.os import dump_yaml

from cwi.env.cfg import make_env_cfg
from cwi.env.grouped import CwiRlEnv
from cwi.env.randomization import RandomizationCfg
from cwi.env.tasks import parse_task_id, task_id
from cwi.files import write_json
from cwi.learning.build import TEACHER_ACTOR_CFG
from cwi.learning.config import active_reward_groups
from cwi.learning.options import STUDENT_TASK_VARIANT, TrainOptions


@dataclass
class TrainResult:
  run_dir: Path
  checkpoint: Path
  iterations: int
  seconds: float
  mean_episode_reward: float | None
  mean_episode_length: float | None


ENV_TERM_STATE = "cwi_env_term_state"
"""Checkpoint `infos` key: the state of the env's command terms that have one (`state_dict`)."""


class CwiRunner(MjlabOnPolicyRunner):
  """mjlab's runner, with atomic checkpoints that also carry the actor's model cfg (so a student
  run can rebuild its teacher from the checkpoint alone) and the state of the env's command terms
  that keep one (a baseline's curriculum), restored on load."""

  def save(self, path: str, infos: dict | None = None) -> None:
    infos = {**(infos or {}), TEACHER_ACTOR_CFG: self.cfg["actor"]}
    infos[ENV_TERM_STATE] = command_term_state(self.env.unwrapped)
    tmp = f"{path}.tmp"
    super().save(tmp, infos)
    os.replace(tmp, path)

  def load(self, path: str, load_cfg=None, strict: bool = True, map_location=None) -> dict:
    infos = super().load(path, load_cfg, strict, map_location)
    manager = self.env.unwrapped.command_manager
    for name, state in ((infos or {}).get(ENV_TERM_STATE) or {}).items():
      if name in manager.active_terms and hasattr(manager.get_term(name), "load_state_dict"):
        manager.get_term(name).load_state_dict(state)
    return infos


def command_term_state(env) -> dict[str, dict]:
  """{term name: state} of the env's command terms with a `state_dict()`."""
  manager = env.command_manager
  terms = {name: manager.get_term(name) for name in manager.active_terms}
  return {name: term.state_dict() for name, term in terms.items() if hasattr(term, "state_dict")}


def task_of(options: TrainOptions) -> str:
  if options.stage == "teacher":
    return task_id(options.robot, "teacher")
  return task_id(options.robot, STUDENT_TASK_VARIANT[options.variant])


def agent_cfg(options: TrainOptions) -> dict:
  """The runner's dict cfg for these options (what params/agent.yaml records): the task's
  registered learner cfg with the options applied."""
  cfg = load_rl_cfg(task_of(options))
  cfg.seed = options.seed
  cfg.max_iterations = options.max_iterations
  cfg.save_interval = options.save_interval
  cfg.logger = options.logger
  cfg.run_name = options.run_name
  cfg.num_steps_per_env = options.num_steps_per_env
  alg = cfg.algorithm
  alg.amp.mode = options.amp
  alg.amp.teacher_discriminators = options.teacher_discriminators
  # One value head per group that carries a reward (no style head without AMP), recorded here.
  alg.reward_groups = active_reward_groups(alg.reward_groups, options.amp)
  alg.single_critic = options.single_critic
  if options.stage == "student":
    if options.distillation == "rl":
      alg.teacher_checkpoint, alg.bc = None, None
    else:
      if options.teacher is None:
        raise ValueError("a student with BC needs --teacher CKPT (a teacher run's checkpoint)")
      alg.teacher_checkpoint = str(options.teacher)
      alg.bc = options.bc or alg.bc
    alg.rl_coef = 0.0 if options.distillation == "bc" else 1.0
  return asdict(cfg)


def run_training(options: TrainOptions, log: Callable[[str], None] = print) -> TrainResult:
  from cwi.variants import configure_agent, configure_env, stage_options

  options = stage_options(options.method, options)
  if options.method != "cwi" and not options.run_name:
    options.run_name = options.method
  if options.num_envs < 1 or options.max_iterations < 1:
    raise ValueError("num_envs and max_iterations must be at least 1")
  for path, what in ((options.resume, "--resume"), (options.teacher, "--teacher")):
    if path is not None and not Path(path).is_file():
      raise FileNotFoundError(f"{what}: checkpoint {path} does not exist")
  task = task_of(options)
  # The registered task's cfg (make_env_cfg), at these options' size, data and randomisation.
  env_cfg = make_env_cfg(
    *parse_task_id(task),
    options.dataset,
    options.num_envs,
    randomization=RandomizationCfg(enabled=options.randomization),
  )
  env_cfg.seed = options.seed
  env_cfg.commands["upper"].source = options.upper_reference
  configure_env(options.method, env_cfg, options.stage, training=True)
  train_cfg = agent_cfg(options)
  configure_agent(options.method, train_cfg, options.stage)
  stamp = datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
  run_dir = Path(options.log_root).resolve() / train_cfg["experiment_name"]
  run_dir = run_dir / (f"{stamp}_{options.run_name}" if options.run_name else stamp)
  log(f"[cwi] {task}: {options.num_envs} envs on {options.device}, run {run_dir}")

  env = CwiRlEnv(env_cfg, device=options.device)
  wrapped = RslRlVecEnvWrapper(env, clip_actions=train_cfg.get("clip_actions"))
  try:
    dump_yaml(run_dir / "params" / "env.yaml", asdict(env_cfg))
    dump_yaml(run_dir / "params" / "agent.yaml", train_cfg)
    runner = CwiRunner(wrapped, train_cfg, str(run_dir), options.device)
    if options.resume is not None:
      runner.load(options.resume, map_location=options.device)
      # rsl_rl stores the index of the last finished iteration and would start learn() there
      # again (repeating its number and its checkpoint name); continue with the next one.
      runner.current_learning_iteration += 1
      log(f"[cwi] resumed from {options.resume} at iteration {runner.current_learning_iteration}")
    elif options.stage == "student" and options.init_critic_from_teacher and options.teacher:
      _init_critic_from(runner, Path(options.teacher), log)
    start = time.time()
    runner.learn(options.max_iterations, init_at_random_ep_len=True)
    seconds = time.time() - start
  finally:
    env.close()
  last = runner.current_learning_iteration
  checkpoint = run_dir / f"model_{last}.pt"
  rewards, lengths = list(runner.logger.rewbuffer), list(runner.logger.lenbuffer)
  result = TrainResult(
    run_dir,
    checkpoint,
    options.max_iterations,
    seconds,
    sum(rewards) / len(rewards) if rewards else None,
    sum(lengths) / len(lengths) if lengths else None,
  )
  write_json(run_dir / "summary.json", _summary(task, options, result))
  return result


def _init_critic_from(runner: CwiRunner, teacher: Path, log: Callable[[str], None]) -> None:
  """Start the student's critic heads from the teacher's (same `critic` group and groups)."""
  saved = torch.load(teacher, map_location=runner.device, weights_only=False)
  try:
    runner.alg.critic.load_state_dict(saved["critic_state_dict"])
    log(f"[cwi] critic initialised from the teacher {teacher}")
  except (KeyError, RuntimeError) as err:
    log(f"[cwi] critic not initialised from the teacher ({err.__class__.__name__}: shapes differ)")


def _summary(task: str, options: TrainOptions, result: TrainResult) -> dict:
  def finite(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None

  return {
    "task": task,
    "options": asdict(options),
    "run_dir": str(result.run_dir),
    "checkpoint": str(result.checkpoint),
    "iterations": result.iterations,
    "seconds": round(result.seconds, 2),
    "mean_episode_reward": finite(result.mean_episode_reward),
    "mean_episode_length": finite(result.mean_episode_length),
  }


def describe(result: TrainResult) -> str:
  reward = result.mean_episode_reward
  reward_s = f"{reward:.3f}" if reward is not None else "n/a (no episode ended)"
  return (
    f"trained {result.iterations} iterations in {result.seconds:.1f} s; mean episode reward "
    f"{reward_s}\n  checkpoint {result.checkpoint}\n  logs {result.run_dir}"
  )
