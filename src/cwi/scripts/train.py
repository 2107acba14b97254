"""`cwi train teacher|student`: a CWI task, the multi-critic learner, logs and checkpoints.

A run lives in `<log_root>/<experiment>/<timestamp>[_<name>]/` (a folder of its own: when that
name is taken, `-2`, `-3`, ... is appended; an existing folder is never reused): `params/env.yaml`
and `params/agent.yaml` (the resolved cfgs, as mjlab's train writes them), tensorboard event files
(or wandb when chosen), `model_<it>.pt` every `save_interval` iterations and at the end (written
atomically: a checkpoint is never half-written, and holds only tensors and plain types, so
`cwi.checkpoints.load_checkpoint` reads it without running code), and `summary.json` at the end.
A NaN in the observations, rewards, actions or losses stops the run with the reason
(`FloatingPointError`); Ctrl-C saves a last checkpoint and stops it (`TrainingInterrupted`);
either way the checkpoints written before stay and `summary.json` says why it stopped. A
checkpoint that cannot be written (disk full) leaves no temporary file (`CheckpointWriteError`).
A run whose setup fails (a damaged `--resume` or `--teacher` checkpoint) leaves no folder.

A script, as mjlab's `scripts/train.py`: it puts a task (`cwi.tasks`), a method (`cwi.variants`)
and the learner's runner (`cwi.learning.runner.CwiRunner`) together.

What a `--resume` or `--teacher` checkpoint's run fixes comes from its `summary.json`
(`RUN_FIXES`, `TEACHER_FIXES`): an option left at its `TrainOptions` default takes the run's
value; one given with another value is an error naming both.
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from datetime import datetime
from pathlib import Path

from mjlab.envs import ManagerBasedRlEnvCfg
from mjlab.rl import RslRlVecEnvWrapper
from mjlab.utils.os import dump_yaml

from cwi.checkpoints import CheckpointError, load_checkpoint, printable
from cwi.env.amplitude_ramp import use_amplitude_ramp
from cwi.env.commands import UPPER_COMMAND, UpperReferenceCommandCfg, command_cfg
from cwi.env.grouped import CwiRlEnv
from cwi.env.randomization import RandomizationCfg
from cwi.files import write_json
from cwi.learning.config import CwiPpoAlgorithmCfg, active_reward_groups
from cwi.learning.distributed import process_device, ranks_from_env
from cwi.learning.mc_ppo import MultiCriticPPO
from cwi.learning.options import CPU_AMP_BATCH_SIZE, STUDENT_TASK_VARIANT, TrainOptions
from cwi.learning.runner import CwiRunner
from cwi.runs import SUMMARY_FILE, TrainedRun, checkpoint_path, last_checkpoint
from cwi.tasks.env_cfg import make_env_cfg, use_standing_starts
from cwi.tasks.ids import as_variant, parse_task_id, task_id
from cwi.tasks.registry import registered_rl_cfg


@dataclass
class TrainResult:
  run_dir: Path
  checkpoint: Path
  iterations: int
  seconds: float
  mean_episode_reward: float | None
  mean_episode_length: float | None


class TrainingInterrupted(Exception):
  """Ctrl-C stopped the run; `checkpoint` is the last one it saved (None if none was)."""

  def __init__(self, message: str, checkpoint: Path | None) -> None:
    super().__init__(message)
    self.checkpoint = checkpoint


def _updates(runner: CwiRunner) -> int:
  """The learner's count of finished updates (rsl_rl's runner types `alg` as its PPO)."""
  alg = runner.alg
  if not isinstance(alg, MultiCriticPPO):
    raise TypeError(f"the runner's learner is a {type(alg).__name__}, not CWI's MultiCriticPPO")
  return alg.iteration


def task_of(options: TrainOptions) -> str:
  if options.stage == "teacher":
    return task_id(options.robot, "teacher")
  return task_id(options.robot, as_variant(STUDENT_TASK_VARIANT[options.variant]))


def agent_cfg(options: TrainOptions) -> dict:
  """The runner's dict cfg for these options (what params/agent.yaml records): the task's
  registered learner cfg with the options applied."""
  cfg = registered_rl_cfg(task_of(options))
  cfg.seed = options.seed
  cfg.max_iterations = options.max_iterations
  cfg.save_interval = options.save_interval
  cfg.logger = options.logger
  cfg.run_name = options.run_name
  cfg.num_steps_per_env = options.num_steps_per_env
  alg = cfg.algorithm
  if not isinstance(alg, CwiPpoAlgorithmCfg):  # Typed as mjlab's PPO cfg in the runner cfg.
    raise TypeError(f"task {task_of(options)}: its algorithm cfg is not CWI's learner")
  alg.amp.mode = options.amp
  alg.amp.teacher_discriminators = options.teacher_discriminators
  # One value head per group that carries a reward (no style head without AMP), recorded here.
  alg.reward_groups = active_reward_groups(alg.reward_groups, options.amp)
  alg.single_critic = options.single_critic
  if options.stage == "student" and (options.reference_bc or 0) > 0:
    raise ValueError("--reference-bc is the teacher's (a student distils its teacher)")
  if options.amp_batch_size is None and options.device.startswith("cpu"):
    alg.amp.batch_size = CPU_AMP_BATCH_SIZE
  if options.stage == "student":
    if options.distillation == "rl":
      alg.teacher_checkpoint, alg.bc = None, None
    else:
      if options.teacher is None:
        raise ValueError("a student with BC needs --teacher CKPT (a teacher run's checkpoint)")
      alg.teacher_checkpoint = str(options.teacher)
      alg.bc = options.bc or alg.bc
    alg.rl_coef = 0.0 if options.distillation == "bc" else 1.0
  train = asdict(cfg)
  for name, (path, _) in LEARNER_SETTINGS.items():
    value = getattr(options, name)
    if value is not None:
      *parents, key = path
      _at_path(train, parents)[key] = value
  return train


LEARNER_SETTINGS: dict[str, tuple[tuple[str, ...], type]] = {
  "init_std": (("actor", "distribution_cfg", "init_std"), float),
  "learning_rate": (("algorithm", "learning_rate"), float),
  "lr_schedule": (("algorithm", "schedule"), str),
  "entropy_coef": (("algorithm", "entropy_coef"), float),
  "amp_batch_size": (("algorithm", "amp", "batch_size"), int),
  "amp_grad_penalty": (("algorithm", "amp", "grad_penalty_weight"), float),
  "reference_bc": (("algorithm", "reference_bc"), float),
}
"""Each learner option of `TrainOptions` -> its place in the runner's dict cfg and its type: where
`agent_cfg` writes a given one and `with_learner_settings` reads the one a run used."""


def _at_path(cfg: dict, path: list[str] | tuple[str, ...]):
  for key in path:
    cfg = cfg[key]
  return cfg


RUN_FIXES = ("robot", "variant", "method", "dataset", "amp", "single_critic")
"""What a `--resume` checkpoint's run fixes (its task, method, data and learner)."""
RUN_DEFAULTS = (
  "num_envs",
  "num_steps_per_env",
  "start_state",
  "walk_start_candidates",
  *LEARNER_SETTINGS,
)
"""What a `--resume` run gives the options left out (its size, start states and learner
settings); a given one wins (a curriculum step, another machine's size)."""
TEACHER_FIXES = ("robot", "method", "dataset", "amp")
"""What a `--teacher` checkpoint's run fixes for its student (robot and data: the student acts on
the teacher's body and is rewarded by its discriminators; method and AMP mode: its stage)."""
TEACHER_DEFAULTS = ("start_state",)
"""What a `--teacher` run gives its student's options left out (and not taken from `--resume`):
the start states the teacher learnt to act from, where its actions are worth imitating."""


def given(options: TrainOptions, name: str) -> bool:
  """Whether option `name` was given: it differs from the `TrainOptions` default (the rule by
  which a run's own facts fill the options left at their defaults)."""
  return getattr(options, name) != getattr(TrainOptions(), name)


def take_from_run(options: TrainOptions, run: TrainedRun, what: str, names: tuple[str, ...]):
  """`options` with each of `names` left at its default taken from `run`'s summary; a given one
  that contradicts the run's is a ValueError naming both."""
  recorded = run.options
  changes = {}
  for name in names:
    if name not in recorded or (name == "variant" and run.stage == "teacher"):
      continue
    theirs, ours = recorded[name], getattr(options, name)
    if not given(options, name):
      changes[name] = theirs
    elif not _same_option(name, ours, theirs):
      flag = "--" + name.replace("_", "-")
      raise ValueError(
        f"{flag} {printable(ours)} contradicts {what} {printable(run.checkpoint, 400)}, whose run "
        f"has {name} {printable(theirs)} ({printable(run.folder / SUMMARY_FILE, 400)}); leave "
        f"{flag} out to take the run's"
      )
  known = {f.name for f in fields(TrainOptions)}
  return replace(options, **{k: v for k, v in changes.items() if k in known})


def defaults_from_run(
  options: TrainOptions, run: TrainedRun, names: tuple[str, ...]
) -> TrainOptions:
  """`options` with each of `names` left at its default set to `run`'s value, if it has one."""
  recorded = run.options
  return replace(
    options, **{k: recorded[k] for k in names if not given(options, k) and k in recorded}
  )


def _same_option(name: str, ours: object, theirs: object) -> bool:
  if name == "dataset" and ours and theirs:
    return Path(str(ours)).resolve() == Path(str(theirs)).resolve()
  return ours == theirs


def from_checkpoint_runs(options: TrainOptions) -> TrainOptions:
  """`options` completed from the runs of `--resume` and `--teacher` (read and checked here,
  before anything is built: a missing, damaged or mismatched checkpoint is one error)."""
  if options.resume is not None:
    run = _open_run("--resume", options.resume)
    if run.summary is not None:
      options = take_from_run(options, run, "--resume", RUN_FIXES)
      options = defaults_from_run(options, run, RUN_DEFAULTS)
      if run.task != task_of(options):
        raise ValueError(
          f"--resume {printable(options.resume, 400)}: a checkpoint of {run.task}, this run "
          f"trains {task_of(options)} (resume a run with its own stage and variant)"
        )
  if options.teacher is not None:
    run = _open_run("--teacher", options.teacher)
    if run.summary is not None:
      if run.stage != "teacher":
        raise ValueError(
          f"--teacher {printable(options.teacher, 400)}: a checkpoint of {run.task}, not of a "
          "teacher run (`cwi train teacher`)"
        )
      options = take_from_run(options, run, "--teacher", TEACHER_FIXES)
      options = defaults_from_run(options, run, TEACHER_DEFAULTS)
  return options


def _open_run(flag: str, checkpoint: str) -> TrainedRun:
  try:
    return TrainedRun.open(checkpoint)
  except FileNotFoundError as err:
    raise FileNotFoundError(f"{flag}: {err}") from None
  except CheckpointError as err:
    raise CheckpointError(f"{flag}: {err}") from None


def with_learner_settings(options: TrainOptions, train_cfg: dict) -> TrainOptions:
  """`options` with the learner settings left out set to the values `train_cfg` uses, so that the
  run's summary records them and a `--resume` (on another device, or after a default changed)
  continues with the same ones."""
  used = {
    name: kind(_at_path(train_cfg, path))
    for name, (path, kind) in LEARNER_SETTINGS.items()
    if getattr(options, name) is None
  }
  return replace(options, **used)


def new_run_dir(parent: Path, name: str) -> Path:
  """A new folder `parent/name`, or `name-2`, `name-3`, ... when that one exists: made here, so
  two runs started in the same second with the same name never share one."""
  parent.mkdir(parents=True, exist_ok=True)
  for n in range(1, 10_000):
    path = parent / (name if n == 1 else f"{name}-{n}")
    try:
      path.mkdir()
    except FileExistsError:
      continue
    return path
  raise FileExistsError(f"{parent}: no free run folder name for {name}")


def training_env_cfg(options: TrainOptions) -> ManagerBasedRlEnvCfg:
  """The env cfg a run of `options` (completed from its checkpoint runs) trains on: the
  registered task's (make_env_cfg) at the options' size, data and randomisation, with its upper
  reference, its method's changes and its start states."""
  from cwi.variants import configure_env

  env_cfg = make_env_cfg(
    *parse_task_id(task_of(options)),
    options.dataset,
    options.num_envs,
    randomization=RandomizationCfg(enabled=options.randomization),
  )
  upper = command_cfg(env_cfg.commands, UPPER_COMMAND, UpperReferenceCommandCfg)
  upper.source = options.upper_reference
  configure_env(options.method, env_cfg, options.stage, training=True)
  if options.upper_amplitude is not None:  # After the method's: it scales M_u, which they replace.
    use_amplitude_ramp(env_cfg, options.upper_amplitude)
  if options.start_state == "standing":  # After the method's own reset choices: it overrides them.
    use_standing_starts(env_cfg)
  elif options.walk_start_candidates is not None and upper.reset is not None:
    upper.reset.walk_start_candidates = options.walk_start_candidates
  return env_cfg


def run_training(options: TrainOptions, log: Callable[[str], None] = print) -> TrainResult:
  from cwi.variants import configure_agent, stage_options

  if options.num_envs < 1 or options.max_iterations < 1:
    raise ValueError("num_envs and max_iterations must be at least 1")
  positive = ("init_std", "learning_rate", "amp_batch_size", "amp_grad_penalty")
  for name in (*positive, "entropy_coef", "reference_bc"):
    value = getattr(options, name)
    if value is not None and not (
      math.isfinite(value) and (value > 0 if name in positive else value >= 0)
    ):
      expected = "a positive number" if name in positive else "a number >= 0"
      raise ValueError(f"--{name.replace('_', '-')} {value}: expected {expected}")
  if options.upper_amplitude is not None and options.upper_reference != "m_u":
    raise ValueError(
      f"--upper-amplitude scales M_u's references; --upper-reference {options.upper_reference} "
      "replaces them"
    )
  options = from_checkpoint_runs(options)
  if options.start_state is None:
    options = replace(options, start_state="data")
  candidates = options.walk_start_candidates
  if candidates is not None:
    if isinstance(candidates, bool) or not isinstance(candidates, int) or candidates < 1:
      raise ValueError(f"--walk-start-candidates {candidates}: expected an integer >= 1")
    if options.start_state != "data":
      raise ValueError(
        f"--walk-start-candidates picks data starts; --start-state {options.start_state} has none"
      )
  ranks = ranks_from_env()
  options = replace(options, device=process_device(options.device, ranks))
  options = stage_options(options.method, options)
  if options.method != "cwi" and not options.run_name:
    options.run_name = options.method
  task = task_of(options)
  env_cfg = training_env_cfg(options)
  # Each process of a torchrun its own seed; only rank 0 writes the run folder.
  rank = ranks.global_rank
  env_cfg.seed = options.seed + rank
  train_cfg = agent_cfg(options)
  configure_agent(options.method, train_cfg, options.stage)
  options = with_learner_settings(options, train_cfg)
  stamp = datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
  experiment = Path(options.log_root).resolve() / train_cfg["experiment_name"]
  name = f"{stamp}_{options.run_name}" if options.run_name else stamp
  # Other ranks' folder is scratch (removed at the end): never one that rank 0's name could take.
  run_dir = new_run_dir(experiment, name) if rank == 0 else Path(tempfile.mkdtemp(prefix="cwi-"))
  log(f"[cwi] {task}: {options.num_envs} envs on {options.device}, run {run_dir}")

  env = None
  try:
    env = CwiRlEnv(env_cfg, device=options.device)
    wrapped = RslRlVecEnvWrapper(env, clip_actions=train_cfg.get("clip_actions"))
    dump_yaml(run_dir / "params" / "env.yaml", asdict(env_cfg))
    dump_yaml(run_dir / "params" / "agent.yaml", train_cfg)
    runner = CwiRunner(wrapped, train_cfg, str(run_dir), options.device)
    runner.save_replay = options.replay_file
    if options.resume is not None:
      runner.load(options.resume, map_location=options.device)
      # rsl_rl stores the index of the last finished iteration and would start learn() there
      # again (repeating its number and its checkpoint name); continue with the next one.
      runner.current_learning_iteration += 1
      log(f"[cwi] resumed from {options.resume} at iteration {runner.current_learning_iteration}")
      if runner.replay_note:
        log(f"[cwi] {runner.replay_note}")
    elif options.stage == "student" and options.init_critic_from_teacher and options.teacher:
      _init_critic_from(runner, Path(options.teacher), log)
  except BaseException:
    # Nothing was trained: no folder is left behind.
    if env is not None:
      env.close()
    shutil.rmtree(run_dir, ignore_errors=True)
    raise
  updates = _updates(runner)
  start = time.time()
  stopped: BaseException | None = None
  try:
    runner.learn(options.max_iterations, init_at_random_ep_len=True)
  except (KeyboardInterrupt, FloatingPointError) as err:
    stopped = err
  finally:
    seconds = time.time() - start
    try:
      if isinstance(stopped, KeyboardInterrupt) and _updates(runner) > updates and rank == 0:
        # The policy after the last finished update, under the last finished iteration's name
        # (other ranks' folders are scratch: nothing of theirs is kept).
        runner.save(str(checkpoint_path(run_dir, runner.current_learning_iteration)))
    finally:
      if runner.logger.writer is not None and stopped is not None:
        runner.logger.stop_logging_writer()
      env.close()
  checkpoint = last_checkpoint(run_dir) if stopped is not None else None
  checkpoint = checkpoint or checkpoint_path(run_dir, runner.current_learning_iteration)
  rewards, lengths = list(runner.logger.rewbuffer), list(runner.logger.lenbuffer)
  result = TrainResult(
    run_dir,
    checkpoint,
    _updates(runner) - updates,
    seconds,
    sum(rewards) / len(rewards) if rewards else None,
    sum(lengths) / len(lengths) if lengths else None,
  )
  summary = _summary(task, options, result)
  if stopped is not None:
    summary["stopped"] = "interrupted" if isinstance(stopped, KeyboardInterrupt) else str(stopped)
    summary["checkpoint"] = str(checkpoint) if checkpoint.is_file() else None
  if rank == 0:
    write_json(run_dir / SUMMARY_FILE, summary)
  else:
    shutil.rmtree(run_dir, ignore_errors=True)
  if isinstance(stopped, KeyboardInterrupt) and rank != 0:
    # Its scratch folder is gone; rank 0 says where the checkpoint is.
    raise TrainingInterrupted(f"training interrupted on rank {rank} (rank 0 saves the run)", None)
  if isinstance(stopped, KeyboardInterrupt):
    saved = checkpoint if checkpoint.is_file() else None
    where = f"last checkpoint {saved}" if saved else "no checkpoint was written"
    raise TrainingInterrupted(f"training interrupted; {where}; run {run_dir}", saved)
  if stopped is not None:
    raise stopped
  return result


def _init_critic_from(runner: CwiRunner, teacher: Path, log: Callable[[str], None]) -> None:
  """Start the student's critic heads from the teacher's (same `critic` group and groups)."""
  saved = load_checkpoint(teacher, map_location=runner.device)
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
