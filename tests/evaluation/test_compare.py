"""`cwi.evaluation.compare` and `cwi compare` on metric JSONs written here with chosen values, and
on a real run folder it evaluates itself."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import replace
from pathlib import Path

import pytest

from cwi.evaluation.compare import (
  TABLE_COLUMNS,
  ablation_table,
  best_significance,
  gather_results,
  label,
  load_result,
  mark_not_comparable,
  normalise,
  normalise_intervals,
  write_comparison,
)

# Full is best on SR (higher is better), p_ee, v_err; NoDistill has the lowest (best) locomotion
# errors and d_dtw but is not comparable there; SingleAMP is best on R_ee; NoAMP on nothing.
VALUES = {
  "Full": dict(SR=98.0, v_err=0.100, omega_err=0.1825, h_err_mm=19.65, p_ee_mm=42.91,
               R_ee_rad=0.1708, d_dtw=0.452, q_ddot_p95=28.8),
  "NoDistill": dict(SR=90.0, v_err=0.099, omega_err=0.147, h_err_mm=19.43, p_ee_mm=173.2,
                    R_ee_rad=0.6723, d_dtw=0.444, q_ddot_p95=28.1),
  "SingleAMP": dict(SR=97.0, v_err=0.110, omega_err=0.192, h_err_mm=21.07, p_ee_mm=42.93,
                    R_ee_rad=0.1696, d_dtw=0.615, q_ddot_p95=35.1),
  "NoAMP": dict(SR=96.0, v_err=0.125, omega_err=0.242, h_err_mm=22.52, p_ee_mm=42.92,
                R_ee_rad=0.1702, d_dtw=1.413, q_ddot_p95=39.3),
}  # fmt: skip
for i, values in enumerate(VALUES.values()):
  values.update(p_err_mm=30.0 + i, R_err_rad=0.2)


def _write_eval(root: Path, name: str, metrics: dict, intervals: dict | None = None) -> Path:
  """A run folder as `cwi train` + `cwi eval` leave it: model_<it>.pt and its .eval.json (with
  `metrics_ci95` when `intervals` is given, as an older `cwi eval` without it)."""
  run = root / name
  run.mkdir(parents=True)
  (run / "model_5.pt").write_bytes(b"old")
  (run / "model_10.pt").write_bytes(b"last")
  data = {
    "task": "Cwi-Student-Oli",
    "metrics": metrics,
    "protocol": {"version": 1, "episodes": 64, "seed": 0},
    "checkpoint": {"path": str(run / "model_10.pt"), "sha256_16": f"sha-{name}", "iteration": 10},
  }
  if intervals is not None:
    data["metrics_ci95"] = intervals
  (run / "model_10.eval.json").write_text(json.dumps(data))
  return run


@pytest.fixture
def runs(tmp_path: Path) -> list[Path]:
  return [_write_eval(tmp_path / "runs", name, m) for name, m in VALUES.items()]


def _results(runs: list[Path]):
  results = [load_result(run) for run in runs]
  return mark_not_comparable(results, "NoDistill")


def test_load_result_from_folder_or_file_and_names(runs):
  from_folder = load_result(runs[0])
  assert from_folder.name == "Full" and from_folder.source == runs[0] / "model_10.eval.json"
  assert from_folder.value("SR") == 98.0 and from_folder.checkpoint["iteration"] == 10
  named = load_result(runs[0] / "model_10.eval.json", "CWI")
  assert named.name == "CWI" and named.task == "Cwi-Student-Oli"


def test_bad_paths_give_an_error_naming_them(tmp_path):
  missing = tmp_path / "nowhere"
  with pytest.raises(FileNotFoundError, match="nowhere"):
    load_result(missing)
  empty = tmp_path / "empty_run"
  empty.mkdir()
  with pytest.raises(FileNotFoundError, match="empty_run"):
    load_result(empty)
  junk = tmp_path / "junk.eval.json"
  junk.write_text('{"task": "x"}')
  with pytest.raises(ValueError, match=re.escape(str(junk))):
    load_result(junk)


def test_normalise_best_is_one_worst_is_zero():
  assert normalise([1.0, 3.0, 2.0], higher_is_better=True) == [0.0, 1.0, 0.5]
  assert normalise([1.0, 3.0, 2.0], higher_is_better=False) == [1.0, 0.0, 0.5]
  assert normalise([2.0, 2.0], higher_is_better=False) == [0.5, 0.5]
  assert normalise([None, math.nan, 4.0, 1.0], higher_is_better=False) == [None, None, 0.0, 1.0]


def test_table_columns_best_marks_and_dagger(runs):
  results = _results(runs)
  md, flat = ablation_table(results)
  rows = [[r[0], *r[1::3]] for r in csv.reader(io.StringIO(flat))]  # the value columns
  expected = ["Method", *(label(m) for m in TABLE_COLUMNS)]
  assert rows[0] == expected
  assert expected[1:] == [
    "SR (%)",
    "v_err (m/s)",
    "omega_err (rad/s)",
    "h_err (mm)",
    "p_ee (mm)",
    "R_ee (rad)",
    "d_dtw (rad)",
    "q_ddot_p95 (rad/s^2)",
  ]
  assert md.splitlines()[0] == "| " + " | ".join(expected) + " |"
  assert "** (n.s.)" not in md and "not tested" in md  # no intervals: the marks are not tested
  assert [r[0] for r in rows[1:]] == ["Full", "NoDistill†", "SingleAMP", "NoAMP"]
  table = {r[0]: dict(zip(expected[1:], r[1:], strict=True)) for r in rows[1:]}
  full, nodistill, single = table["Full"], table["NoDistill†"], table["SingleAMP"]
  assert full["SR (%)"] == "98*"  # higher is better
  assert full["v_err (m/s)"] == "0.1*" and full["omega_err (rad/s)"] == "0.1825*"
  assert full["h_err (mm)"] == "19.65*" and full["p_ee (mm)"] == "42.91*"
  assert full["d_dtw (rad)"] == "0.452*" and full["q_ddot_p95 (rad/s^2)"] == "28.8*"
  assert single["R_ee (rad)"] == "0.1696*"
  for column in ("v_err (m/s)", "omega_err (rad/s)", "h_err (mm)"):
    assert nodistill[column].endswith("†") and "*" not in nodistill[column]
  assert nodistill["p_ee (mm)"] == "173.2"  # ranked (and worst)
  md_rows = {line.split(" | ")[0]: line for line in md.splitlines() if line.startswith("| **")}
  assert "**0.1825** n/a" in md_rows["| **Full**"] and "**98** n/a" in md_rows["| **Full**"]
  assert "*0.147*†" in md_rows["| **NoDistill†**"] and "**0.147**" not in md
  assert "**0.1696**" in md_rows["| **SingleAMP**"]
  assert "† *NoDistill*" in md


def test_write_comparison_files_and_report(runs, tmp_path):
  results = _results(runs)
  out = tmp_path / "cmp"
  written = write_comparison(results, out)
  assert sorted(written) == sorted(
    ["comparison.png", "comparison.svg", "ablation.md", "ablation.csv", "report.md"]
  )
  for path in written.values():
    assert path.parent == out and path.stat().st_size > 0
  assert (out / "comparison.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  assert "<svg" in (out / "comparison.svg").read_text()
  assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []
  text = (out / "report.md").read_text()
  assert "comparison.png" in text and "| Method |" in text and "cwi code commit:" in text
  for run, result in zip(runs, results, strict=True):
    assert str(run / "model_10.pt") in text and f"sha-{result.name}" in text


def test_radar_chart_skips_missing_values_with_a_note(runs, tmp_path):
  results = _results(runs)
  results[2].metrics["SR"] = None
  write_comparison(results, tmp_path / "cmp")
  assert "SingleAMP: SR n/a (skipped)" in (tmp_path / "cmp" / "report.md").read_text()


def test_duplicate_names_are_refused(runs, tmp_path):
  with pytest.raises(ValueError, match="--names"):
    write_comparison([load_result(runs[0]), load_result(runs[0])], tmp_path / "cmp")


def test_cli_end_to_end(runs, tmp_path, capsys):
  from cwi.cli import main

  out = tmp_path / "cli_out"
  names = ["CWI", "w/o Distill", "Single AMP", "w/o AMP"]
  argv = ["compare", *map(str, runs), "--out", str(out), "--names", *names]
  assert main([*argv, "--no-distill", "w/o Distill"]) == 0
  printed = capsys.readouterr().out
  assert "| Method | SR (%) |" in printed and "w/o Distill†" in printed
  assert f"written: {out / 'report.md'}" in printed
  assert "CWI" in (out / "ablation.csv").read_text()
  assert main([*argv, "--no-distill", "nobody"]) == 2
  assert "nobody" in capsys.readouterr().err
  assert main(["compare", str(tmp_path / "missing"), "--out", str(out)]) == 2
  assert "missing" in capsys.readouterr().err


def test_mixed_protocols_are_refused_naming_the_difference(runs):
  shorter = runs[1] / "model_10.eval.json"
  data = json.loads(shorter.read_text())
  data["protocol"]["episodes"] = 8
  shorter.write_text(json.dumps(data))
  with pytest.raises(ValueError, match="episodes: 64 vs 8"):
    gather_results(runs, log=lambda _: None)


def test_a_no_distill_run_is_marked_from_its_summary(runs):
  (runs[1] / "summary.json").write_text(json.dumps({"options": {"method": "no-distill"}}))
  results = gather_results(runs, log=lambda _: None)
  assert [r.not_comparable_locomotion for r in results] == [False, True, False, False]


def test_a_run_without_metrics_is_evaluated_with_the_given_protocol(
  tmp_path, oli_dataset, oli_teacher_run
):
  import shutil

  from cwi.evaluation.protocol import EvalProtocol

  run = tmp_path / "teacher_run"
  run.mkdir()
  for name in (oli_teacher_run.checkpoint.name, "summary.json"):
    shutil.copy(oli_teacher_run.run_dir / name, run / name)
  protocol = EvalProtocol(episodes=2, episode_s=0.2, dataset=str(oli_dataset))
  (result,) = gather_results([run], ["teacher"], protocol, log=lambda _: None)
  assert result.source == run / "model_0.eval.json" and result.source.is_file()
  assert result.protocol["episodes"] == 2 and result.name == "teacher"
  assert 0.0 <= result.value("SR") <= 100.0


# 95 % intervals per method and column, with the verdict on the best mark each column should get
# by the rule of `best_significance` (hand-derived; NoDistill is ranked only on p_ee / R_ee).
INTERVALS = {
  "Full": dict(SR=[96.0, 99.5], v_err=[0.098, 0.102], omega_err=[0.18, 0.185],
               h_err_mm=[19.0, 20.0], p_ee_mm=[42.0, 42.95], R_ee_rad=[0.168, 0.172],
               d_dtw=[0.44, 0.46], q_ddot_p95=[28.0, 29.0]),
  "NoDistill": dict(SR=[85.0, 94.0], v_err=[0.09, 0.11], omega_err=[0.14, 0.15],
                    h_err_mm=[19.0, 20.0], p_ee_mm=[170.0, 176.0], R_ee_rad=[0.66, 0.68],
                    d_dtw=[0.43, 0.45], q_ddot_p95=[27.0, 29.0]),
  "SingleAMP": dict(SR=[95.0, 98.5], v_err=[0.108, 0.112], omega_err=[0.19, 0.194],
                    h_err_mm=[20.0, 22.0], p_ee_mm=[42.92, 43.0], R_ee_rad=[0.165, 0.174],
                    d_dtw=[0.6, 0.63], q_ddot_p95=[34.0, 36.0]),
  "NoAMP": dict(SR=[93.0, 98.0], v_err=[0.09, 0.16], omega_err=[0.24, 0.245],
                h_err_mm=[22.0, 23.0], p_ee_mm=[42.5, 43.5], R_ee_rad=[0.169, 0.171],
                d_dtw=[1.3, 1.5], q_ddot_p95=[38.0, 40.0]),
}  # fmt: skip
VERDICTS = {
  "SR": "not significant",  # Full's [96, 99.5] overlaps SingleAMP's and NoAMP's
  "v_err": "not significant",  # clear of the runner-up (SingleAMP), not of NoAMP's wide one
  "omega_err": "significant",  # NoDistill's lower value is not ranked
  "h_err_mm": "not significant",  # Full's 20.0 touches SingleAMP's 20.0: closed intervals
  "p_ee_mm": "not significant",
  "R_ee_rad": "not significant",
  "d_dtw": "significant",
  "q_ddot_p95": "significant",
}


@pytest.fixture
def runs_with_intervals(tmp_path: Path) -> list[Path]:
  root = tmp_path / "ci_runs"
  return [_write_eval(root, name, m, INTERVALS[name]) for name, m in VALUES.items()]


def test_best_marks_are_tested_against_the_intervals(runs_with_intervals):
  results = _results(runs_with_intervals)
  assert {m: best_significance(results, m) for m in TABLE_COLUMNS} == VERDICTS
  md, flat = ablation_table(results)
  rows = list(csv.reader(io.StringIO(flat)))
  assert rows[0][1:4] == ["SR (%)", "SR (%) ci95 lo", "SR (%) ci95 hi"]
  full = dict(zip(rows[0], rows[1], strict=True))
  assert full["SR (%)"] == "98* (n.s.)" and full["d_dtw (rad)"] == "0.452*"
  assert (full["SR (%) ci95 lo"], full["SR (%) ci95 hi"]) == ("96", "99.5")
  full_md = next(line for line in md.splitlines() if line.startswith("| **Full**"))
  assert "**98** (n.s.) [96, 99.5]" in full_md and "**0.452** [0.44, 0.46]" in full_md
  assert "not tested" not in md


def test_ties_and_lone_rows_are_not_claimed_significant(runs_with_intervals):
  results = _results(runs_with_intervals)
  tied = [replace(r, metrics={**r.metrics, "SR": 98.0}) for r in results]
  assert best_significance(tied, "SR") == "not significant"
  assert best_significance(results[:1], "SR") is None  # nothing to compare with
  older = [*results[:3], replace(results[3], intervals={})]
  assert best_significance(older, "d_dtw") is None and best_significance(older, "SR") is None


def test_older_results_without_intervals_load_and_show_n_a(runs, runs_with_intervals, tmp_path):
  mixed = [load_result(runs_with_intervals[0]), *(load_result(r) for r in runs[1:])]
  assert mixed[0].interval("SR") == (96.0, 99.5) and mixed[1].interval("SR") is None
  md, _ = ablation_table(mixed)
  nodistill = next(line for line in md.splitlines() if line.startswith("| **NoDistill**"))
  assert "n/a" in nodistill and "[" not in nodistill
  write_comparison(mixed, tmp_path / "cmp")
  report = (tmp_path / "cmp" / "report.md").read_text()
  assert "## Statistics" in report and "NoDistill: no intervals (older metrics JSON)" in report
  assert "SR (%): best Full: not tested" in report


def test_radar_chart_draws_the_intervals_after_the_same_normalisation(
  runs_with_intervals, runs, tmp_path
):
  results = _results(runs_with_intervals)
  # SR values 98 / 90 / 97 / 96 map to (v - 90) / 8; Full's [96, 99.5] to [0.75, 1.1875].
  bands = normalise_intervals(results, "SR")
  assert bands[0] == pytest.approx((0.75, 1.1875)) and bands[1] == pytest.approx((-0.625, 0.5))
  # Errors are flipped: v_err 0.099..0.125, Full's [0.098, 0.102] -> (1 - 3/26, 1 + 1/26).
  assert normalise_intervals(results, "v_err")[0] == pytest.approx((23 / 26, 27 / 26))
  mixed = [*results[:3], load_result(runs[3])]
  assert normalise_intervals(mixed, "SR")[3] is None
  write_comparison(mixed, tmp_path / "cmp")
  svg = (tmp_path / "cmp" / "comparison.svg").read_text()
  assert 'id="ci95:Full:SR"' in svg and 'id="ci95:SingleAMP:h_err_mm"' in svg
  assert "ci95:NoAMP:" not in svg  # its (older) JSON has no intervals
  assert "NoAMP: no 95 % intervals" in (tmp_path / "cmp" / "report.md").read_text()


def test_bad_intervals_are_named(runs_with_intervals):
  path = runs_with_intervals[0] / "model_10.eval.json"
  data = json.loads(path.read_text())
  data["metrics_ci95"]["SR"] = [99.5, 96.0]
  path.write_text(json.dumps(data))
  with pytest.raises(ValueError, match=re.escape(str(path)) + r".*metrics_ci95'\.SR.*lo <= hi"):
    load_result(path)


def test_results_differing_only_in_bootstrap_settings_are_comparable(runs_with_intervals):
  for k, run in enumerate(runs_with_intervals):
    path = run / "model_10.eval.json"
    data = json.loads(path.read_text())
    data["protocol"]["bootstrap"] = {"resamples": 1000 + k, "seed": 0}
    path.write_text(json.dumps(data))
  assert len(gather_results(runs_with_intervals, log=lambda _: None)) == 4
