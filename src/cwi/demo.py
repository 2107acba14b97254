"""`cwi demo`: the whole pipeline on a fresh machine, with no data, in minutes on a CPU.

Synthetic dataset (motion -> retarget -> M_u / M_l) -> teacher (multi-critic PPO with dual AMP)
for a few iterations -> student (PPO + annealed BC from that teacher) for a few iterations ->
the student evaluated on fresh episodes -> `report.json` / `report.txt`. A few iterations train
nothing useful; the demo shows that every stage runs and what each writes, not a good policy.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from cwi.files import write_file_atomic, write_json

EVAL_METRICS = (
  "lin_vel_error",
  "yaw_rate_error",
  "height_error_m",
  "upper_pos_error_m",
  "hand_pos_error_m",
  "hand_rot_error_rad",
)


@dataclass
class DemoOptions:
  out: str = "cwi_demo"
  """Folder for the dataset link, the runs and the report."""
  robot: str = "oli"
  num_envs: int = 64
  teacher_iterations: int = 20
  student_iterations: int = 20
  eval_steps: int = 250
  """Policy steps of the evaluation (50 per second of sim time)."""
  device: str = "cpu"
  seed: int = 0


def run_demo(options: DemoOptions, log: Callable[[str], None] = print) -> dict:
  from cwi.env.data import ensure_synthetic_dataset
  from cwi.learning.train import TrainOptions, describe, run_training

  out = Path(options.out).resolve()
  out.mkdir(parents=True, exist_ok=True)
  if options.device == "cpu":
    # Small tensor ops dominate at CPU sizes; a second intra-op thread mostly waits.
    torch.set_num_threads(1)
  started = time.time()
  log(f"[demo 1/4] synthetic dataset for {options.robot} (built once, then cached)")
  dataset = ensure_synthetic_dataset(options.robot)
  log(f"           {dataset}")
  common = dict(
    robot=options.robot,
    dataset=str(dataset),
    num_envs=options.num_envs,
    device=options.device,
    seed=options.seed,
    log_root=str(out / "logs"),
    save_interval=max(options.teacher_iterations, options.student_iterations),
  )
  log(f"[demo 2/4] teacher: {options.teacher_iterations} iterations x {options.num_envs} envs")
  teacher = run_training(
    TrainOptions(stage="teacher", max_iterations=options.teacher_iterations, **common), log=log
  )
  log(describe(teacher))
  log(f"[demo 3/4] student (deploy, RL + BC): {options.student_iterations} iterations")
  student = run_training(
    TrainOptions(
      stage="student",
      variant="deploy",
      teacher=str(teacher.checkpoint),
      max_iterations=options.student_iterations,
      **common,
    ),
    log=log,
  )
  log(describe(student))
  log(f"[demo 4/4] evaluating the student for {options.eval_steps} steps")
  metrics = evaluate_checkpoint(
    options.robot, "student", str(dataset), student.checkpoint, options, options.eval_steps
  )
  report = {
    "robot": options.robot,
    "options": asdict(options),
    "dataset": str(dataset),
    "teacher_checkpoint": str(teacher.checkpoint),
    "student_checkpoint": str(student.checkpoint),
    "evaluation": metrics,
    "seconds": round(time.time() - started, 1),
  }
  write_json(out / "report.json", report)
  text = format_report(report)
  write_file_atomic(out / "report.txt", text.encode())
  log(text)
  log(f"written: {out / 'report.txt'}, {out / 'report.json'}, runs under {out / 'logs'}")
  return report


def evaluate_checkpoint(
  robot: str, variant: str, dataset: str, checkpoint: Path, options: DemoOptions, steps: int
) -> dict:
  """Run a checkpoint's policy (its mean action) on fresh episodes without randomisation and
  average the env's per-step metrics over the envs that are running; count the failures."""
  from mjlab.rl import RslRlVecEnvWrapper
  from mjlab.tasks.registry import load_rl_cfg

  from cwi.env.cfg import ACTOR_GROUP, make_env_cfg
  from cwi.env.grouped import CwiRlEnv
  from cwi.env.randomization import RandomizationCfg
  from cwi.env.tasks import task_id
  from cwi.learning.build import load_actor

  cfg = make_env_cfg(
    robot, variant, dataset, options.num_envs, randomization=RandomizationCfg(enabled=False)
  )
  cfg.seed = options.seed + 1
  env = RslRlVecEnvWrapper(CwiRlEnv(cfg, device=options.device))
  try:
    base = env.unwrapped
    policy = load_actor(
      checkpoint,
      env.get_observations(),
      (ACTOR_GROUP[variant],),
      env.num_actions,
      options.device,
      fallback_cfg=asdict(load_rl_cfg(task_id(robot, variant)).actor),
    )
    names = base.metrics_manager.active_terms
    sums = torch.zeros(len(names), device=base.device)
    failures, time_outs = 0, 0
    obs = env.get_observations()
    with torch.inference_mode():
      for _ in range(steps):
        obs, _, _, _ = env.step(policy(obs))
        # The manager's values of this step (computed before the auto-reset).
        sums += base.metrics_manager._step_values.mean(dim=0)
        failures += int(base.termination_manager.terminated.sum())
        time_outs += int(base.termination_manager.time_outs.sum())
  finally:
    env.close()
  means = {n: float(v) / steps for n, v in zip(names, sums.tolist(), strict=True)}
  seconds = steps * base.step_dt * options.num_envs
  return {
    "env_seconds": round(seconds, 1),
    "failures_per_minute": round(failures / seconds * 60.0, 2),
    "metrics": {n: round(means[n], 4) for n in EVAL_METRICS if n in means},
  }


def format_report(report: dict) -> str:
  ev = report["evaluation"]
  lines = [
    f"CWI demo ({report['robot']}, {report['seconds']} s)",
    f"  teacher  {report['teacher_checkpoint']}",
    f"  student  {report['student_checkpoint']}",
    f"  student on {ev['env_seconds']} s of fresh episodes: "
    f"{ev['failures_per_minute']} failures per minute",
  ]
  units = {"_m": "m", "_rad": "rad", "lin_vel": "m/s", "yaw_rate": "rad/s"}
  for name, value in ev["metrics"].items():
    unit = next((u for k, u in units.items() if k in name), "")
    lines.append(f"    {name:<20} {value:8.4f} {unit}")
  return "\n".join(lines) + "\n"
