"""`cwi experiment ablation` as a CPU smoke run: each chosen method trains (teacher and student, or
the student alone for no-distill), is evaluated, and lands in the study; a method not built yet is
reported and the rest go on; every method gets the same training budget, planned and printed
before any training."""

from __future__ import annotations

import json
from pathlib import Path

from cwi.evaluation.experiment import ExperimentOptions, run_experiment


def test_ablation_smoke_run(tmp_path, oli_dataset) -> None:
  options = ExperimentOptions(
    out=str(tmp_path / "exp"),
    iterations=2,  # cwi: one teacher and one student iteration; no-distill: two
    num_envs=2,
    num_steps_per_env=4,
    dataset=str(oli_dataset),
    eval_episodes=2,
    eval_episode_s=0.2,
    methods=("cwi", "no-distill"),
  )
  summary = run_experiment(options, log=lambda _: None)
  assert summary["evaluated"] == ["cwi", "no-distill"]
  assert summary["failed"] == {}
  study = tmp_path / "exp" / "study"
  table = (study / "ablation.md").read_text()
  assert "cwi" in table and "no-distill" in table and "†" in table
  assert (study / "comparison.png").stat().st_size > 0
  assert "## Training plan" in (study / "report.md").read_text()
  assert "| no-distill | student 2 | 2 | 16 |" in (study / "plan.md").read_text()
  assert json.loads((tmp_path / "exp" / "experiment.json").read_text()) == summary
  # no-distill trains no teacher.
  runs = {p.parent.name for p in (tmp_path / "exp" / "runs").glob("*/*")}
  assert runs == {"cwi-teacher-oli", "cwi-student-oli"}
  teachers = list((tmp_path / "exp" / "runs" / "cwi-teacher-oli").iterdir())
  assert len(teachers) == 1
  # Its runs are never resumed: checkpoints without the replay buffers beside them.
  assert list(teachers[0].glob("model_*.pt")) and not list(teachers[0].glob("*.replay.pt"))


def test_a_method_not_built_is_reported_and_skipped(tmp_path, monkeypatch) -> None:
  from dataclasses import replace

  from cwi.variants import METHODS

  # Whichever baselines are built by now: mark one as not built.
  monkeypatch.setitem(METHODS, "hover", replace(METHODS["hover"], implemented=False))
  options = ExperimentOptions(study="comparison", out=str(tmp_path / "exp"), methods=("hover",))
  summary = run_experiment(options, log=lambda _: None)
  assert summary["evaluated"] == [] and "NotImplementedError" in summary["failed"]["hover"]


def test_comparison_students_take_the_joint_interface(tmp_path, oli_dataset) -> None:
  options = ExperimentOptions(
    study="comparison",
    out=str(tmp_path / "exp"),
    iterations=1,
    num_envs=2,
    dataset=str(oli_dataset),
    eval_episodes=2,
    eval_episode_s=0.2,
    methods=("falcon",),
  )
  summary = run_experiment(options, log=lambda _: None)
  assert summary["evaluated"] == ["falcon"], summary["failed"]
  runs = {p.parent.name for p in (tmp_path / "exp" / "runs").glob("*/*")}
  assert runs == {"cwi-student-oli-joint"}


def test_the_study_is_the_command_s_first_argument(capsys) -> None:
  from cwi.cli import main

  assert main(["experiment", "comparison", "--methods", "no-mc", "--out", "unused"]) == 2
  assert "not methods of the comparison study" in capsys.readouterr().err


def _fake_training(calls: list, lines: list):
  """A `run_training` stand-in that records each call's stage, iterations and the log lines
  written before it, and returns a result without training."""
  from cwi.scripts.train import TrainResult

  def run_training(options, log=print):
    calls.append(
      {
        "method": options.method,
        "stage": options.stage,
        "iterations": options.max_iterations,
        "env_steps": options.max_iterations * options.num_envs * options.num_steps_per_env,
        "lines_before": len(lines),
      }
    )
    ckpt = f"{options.log_root}/{options.method}-{options.stage}.pt"
    return TrainResult(Path(options.log_root), Path(ckpt), options.max_iterations, 0.0, None, None)

  return run_training


def test_every_method_gets_the_same_budget_planned_before_training(tmp_path, monkeypatch) -> None:
  import cwi.evaluation.compare as compare
  import cwi.scripts.train as train

  calls: list[dict] = []
  lines: list[str] = []
  monkeypatch.setattr(train, "run_training", _fake_training(calls, lines))
  monkeypatch.setattr(compare, "gather_results", lambda *a, **k: [])
  options = ExperimentOptions(
    study="comparison",
    out=str(tmp_path / "exp"),
    iterations=5,  # odd: the teacher gets floor(5 x 0.5) = 2, the student the other 3
    num_envs=3,
    num_steps_per_env=7,
  )
  summary = run_experiment(options, log=lines.append)
  # Every method trains 5 iterations in total, so 5 x 3 x 7 env-steps.
  totals: dict[str, list[int]] = {}
  for c in calls:
    totals.setdefault(c["method"], [0, 0])
    totals[c["method"]][0] += c["iterations"]
    totals[c["method"]][1] += c["env_steps"]
  assert totals == {m: [5, 105] for m in ("cwi", "hover", "falcon", "homie")}
  stages = {(c["method"], c["stage"]): c["iterations"] for c in calls}
  assert stages[("cwi", "teacher")] == 2 and stages[("cwi", "student")] == 3
  assert stages[("falcon", "student")] == 5
  # The plan is printed before the first training call and saved with the study.
  plan_line = next(i for i, line in enumerate(lines) if "training plan" in line)
  assert plan_line < calls[0]["lines_before"]
  plan = summary["plan"]
  assert {p["method"]: p["env_steps"] for p in plan["methods"]} == {
    m: 105 for m in ("cwi", "hover", "falcon", "homie")
  }
  assert plan["rule"] and "floor" in plan["rule"]
  saved = json.loads((tmp_path / "exp" / "experiment.json").read_text())
  assert saved["plan"] == plan
  table = (tmp_path / "exp" / "study" / "plan.md").read_text()
  assert "| cwi | teacher 2 + student 3 | 5 | 105 |" in table
  assert "| falcon | student 5 | 5 | 105 |" in table


def test_bad_budgets_are_refused_before_training(tmp_path, monkeypatch) -> None:
  import pytest

  import cwi.scripts.train as train

  calls: list[dict] = []
  monkeypatch.setattr(train, "run_training", _fake_training(calls, []))
  out = str(tmp_path / "exp")
  with pytest.raises(ValueError, match=r"--iterations.*at least 2"):
    run_experiment(ExperimentOptions(out=out, iterations=1, methods=("cwi",)), log=lambda _: None)
  with pytest.raises(ValueError, match=r"--teacher-share.*\(0, 1\)"):
    run_experiment(ExperimentOptions(out=out, teacher_share=1.0), log=lambda _: None)
  assert calls == []
  # A single-stage method alone may take one iteration.
  run_experiment(
    ExperimentOptions(out=out, iterations=1, methods=("no-distill",)), log=lambda _: None
  )
  assert [c["iterations"] for c in calls] == [1]
