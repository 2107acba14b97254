"""`cwi experiment ablation` as a CPU smoke run: each chosen method trains (teacher and student, or
the student alone for no-distill), is evaluated, and lands in the study; a method not built yet is
reported and the rest go on."""

from __future__ import annotations

import json

from cwi.evaluation.experiment import ExperimentOptions, run_experiment


def test_ablation_smoke_run(tmp_path, oli_dataset) -> None:
  options = ExperimentOptions(
    out=str(tmp_path / "exp"),
    iterations=1,
    num_envs=2,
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
  assert json.loads((tmp_path / "exp" / "experiment.json").read_text()) == summary
  # no-distill trains no teacher.
  runs = {p.parent.name for p in (tmp_path / "exp" / "runs").glob("*/*")}
  assert runs == {"cwi-teacher-oli", "cwi-student-oli"}
  teachers = list((tmp_path / "exp" / "runs" / "cwi-teacher-oli").iterdir())
  assert len(teachers) == 1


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
