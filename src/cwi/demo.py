"""`cwi demo`: the trained policy we ship, then the whole pipeline on a fresh machine, with no data,
in minutes on a CPU.

First the shipped Oli student (`cwi.examples.shipped_policy`) in plain MuJoCo (`cwi sim2sim`) over
the mixed 60 s command script (`cwi.examples.MIXED_SCRIPT`), its tracking errors printed (and a
video with `--video`, where offscreen rendering works). Then: synthetic dataset (motion ->
retarget -> M_u / M_l) -> teacher (multi-critic PPO with dual AMP) for a few iterations -> student
(PPO + annealed BC from that teacher) for a few iterations -> the student evaluated on fresh
episodes -> `report.json` / `report.txt`. A few iterations train nothing useful; that part shows
that every stage runs and what each writes, not a good policy.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TypedDict

from cwi.files import write_file_atomic, write_json


@dataclass
class DemoOptions:
  out: str = "cwi_demo"
  """Folder for the dataset link, the runs and the report."""
  robot: str = "oli"
  num_envs: int = 64
  teacher_iterations: int = 20
  student_iterations: int = 20
  eval_episodes: int = 32
  eval_episode_s: float = 5.0
  device: str = "cpu"
  seed: int = 0
  shipped_policy: bool = True
  """First drive the shipped trained student through the mixed 60 s script in sim2sim."""
  video: bool = False
  """Also record that run to `<out>/shipped_policy.mp4` (skipped, with the reason, where offscreen
  rendering is unavailable). Off by default: software rendering runs at about 0.1x real time, so
  the 60 s take about 10 minutes on a CPU without a GPU."""


class _CommonTrainOptions(TypedDict):
  """The `TrainOptions` fields the teacher and student runs share, typed per field so that
  `TrainOptions(**common)` is checked as the keywords it stands for."""

  robot: str
  dataset: str
  num_envs: int
  device: str
  seed: int
  log_root: str
  save_interval: int


def run_demo(options: DemoOptions, log: Callable[[str], None] = print) -> dict:
  from cwi.env.data import ensure_synthetic_dataset
  from cwi.evaluation.protocol import EvalOptions, run_eval
  from cwi.learning.options import TrainOptions
  from cwi.scripts.train import describe, run_training

  out = Path(options.out).resolve()
  out.mkdir(parents=True, exist_ok=True)
  if options.device == "cpu":
    # Small tensor ops dominate at CPU sizes; a second intra-op thread mostly waits.
    import torch

    torch.set_num_threads(1)
  started = time.time()
  shipped = run_shipped_policy(options, out, log) if options.shipped_policy else None
  log(f"[demo 1/4] synthetic dataset for {options.robot} (built once, then cached)")
  dataset = ensure_synthetic_dataset(options.robot)
  log(f"           {dataset}")
  common = _CommonTrainOptions(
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
  log(f"[demo 4/4] evaluating the student: {options.eval_episodes} episodes (cwi eval)")
  evaluation = run_eval(
    EvalOptions(
      checkpoint=str(student.checkpoint),
      episodes=options.eval_episodes,
      episode_s=options.eval_episode_s,
      seed=options.seed,
      dataset=str(dataset),
      device=options.device,
      out=str(out / "student_eval.json"),
    ),
    log=log,
  )
  report = {
    "robot": options.robot,
    "options": asdict(options),
    "dataset": str(dataset),
    "teacher_checkpoint": str(teacher.checkpoint),
    "student_checkpoint": str(student.checkpoint),
    "evaluation": evaluation,
    "shipped_policy": shipped,
    "seconds": round(time.time() - started, 1),
  }
  write_json(out / "report.json", report)
  text = format_report(report)
  write_file_atomic(out / "report.txt", text.encode())
  log(text)
  log(f"written: {out / 'report.txt'}, {out / 'report.json'}, runs under {out / 'logs'}")
  return report


def run_shipped_policy(options: DemoOptions, out: Path, log: Callable[[str], None]) -> dict | None:
  """The shipped student through the mixed script in sim2sim: its summary (plus the export), or
  None (said in the log) where no policy is shipped for the robot."""
  from cwi.deploy.sim2sim import Sim2simOptions, run_sim2sim
  from cwi.examples import MIXED_SCRIPT, shipped_policy

  try:
    export = shipped_policy(options.robot)
  except FileNotFoundError as err:
    log(f"[demo 0/4] skipped: {err}")
    return None
  log(f"[demo 0/4] the shipped trained student ({export}) in sim2sim: {MIXED_SCRIPT.name}")
  run = Sim2simOptions(
    export=str(export),
    commands=str(MIXED_SCRIPT),
    duration_s=60.0,
    continue_after_fall=True,
    log_file=str(out / "shipped_policy_sim2sim.json"),
    quiet=True,
    video=str(out / "shipped_policy.mp4") if options.video else None,
  )
  if run.video is not None:
    import os
    import sys

    from cwi.deploy.video import rendering_error

    if "mujoco" not in sys.modules and not os.environ.get("MUJOCO_GL"):
      # mujoco picks its GL backend when imported; glfw needs a display, EGL does not.
      os.environ.setdefault("MUJOCO_GL", "glfw" if os.environ.get("DISPLAY") else "egl")

    reason = rendering_error()
    if reason is not None:
      log(f"           no video: {reason}")
      run.video = None
  summary = run_sim2sim(run, log=log)
  summary = {**summary, "fall_count": len(summary["falls"]), "export": str(export)}
  log("           " + _shipped_line(summary))
  provenance = export / "provenance.json"
  if provenance.is_file():  # What the shipped policy is (and is not yet), in its own words.
    import json

    log(f"           {json.loads(provenance.read_text()).get('what', '')} ({provenance})")
  return summary


def _shipped_line(summary: dict) -> str:
  from cwi.metric_catalogue import format_metrics

  return f"shipped policy over 60 s: falls {summary['fall_count']}, " + format_metrics(
    summary["metrics"]
  )


def format_report(report: dict) -> str:
  from cwi.evaluation.protocol import format_table

  shipped = report.get("shipped_policy")
  return (
    f"CWI demo ({report['robot']}, {report['seconds']} s)\n"
    + (f"  {_shipped_line(shipped)}\n  ({shipped['export']})\n" if shipped else "")
    + f"  teacher  {report['teacher_checkpoint']}\n"
    + f"  student  {report['student_checkpoint']}\n"
    + f"{format_table(report['evaluation'])}\n"
  )
