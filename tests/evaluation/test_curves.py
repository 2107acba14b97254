"""`cwi plot`: learning curves from tensorboard event files, as a PNG and the CSV of its points."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cwi.evaluation.curves import load_runs, plot_runs, present_panels, read_scalars
from tests.helpers import small_run

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# tag -> values at iterations 0, 1, 2 (0.1 is not a float32: the CSV must hold the float32).
KNOWN = {
  "Train/mean_reward": [1.5, 2.25, 3.0],
  "Train/mean_episode_length": [10.0, 20.0, 40.0],
  "Loss/reward_loco": [0.1, 0.2, 0.3],
  "Loss/reward_upper": [0.05, 0.06, 0.07],
  "Episode_Metrics/hand_pos_error_m": [0.4, 0.3, 0.2],
  "Episode_Termination/fall": [3.0, 2.0, 1.0],
  "Loss/walk/d_expert": [0.9, 0.8, 0.7],
  "Loss/learning_rate": [1e-3, 6.6e-4, 4.4e-4],
}


def write_events(folder: Path, scalars: dict[str, list[float]], start: int = 0) -> None:
  from torch.utils.tensorboard import SummaryWriter

  writer = SummaryWriter(log_dir=str(folder))
  for tag, values in scalars.items():
    for i, value in enumerate(values):
      writer.add_scalar(tag, value, start + i)
  # Not plotted: its step is seconds, not an iteration.
  writer.add_scalar("Train/mean_reward/time", 7.0, 123)
  writer.close()


def fake_run(folder: Path, scalars: dict[str, list[float]] = KNOWN, envs: int = 8) -> Path:
  write_events(folder, scalars)
  summary = {"options": {"num_envs": envs, "num_steps_per_env": 24}}
  (folder / "summary.json").write_text(json.dumps(summary))
  return folder


def read_csv(path: Path) -> list[dict[str, str]]:
  with open(path, newline="") as f:
    return list(csv.DictReader(f))


def test_csv_holds_exactly_the_logged_values_and_the_png_is_a_png(tmp_path: Path) -> None:
  run = fake_run(tmp_path / "run_a")
  png, table = plot_runs([run], tmp_path / "out" / "curves.png")
  assert png.read_bytes().startswith(PNG_MAGIC) and png.stat().st_size > 10_000
  assert table == tmp_path / "out" / "curves.csv"
  rows = read_csv(table)
  got: dict[str, list[tuple[int, int, float]]] = {}
  for row in rows:
    assert row["run"] == "run_a"
    got.setdefault(row["tag"], []).append(
      (int(row["iteration"]), int(row["env_steps"]), float(row["value"]))
    )
  assert set(got) == set(KNOWN)  # Train/mean_reward/time is not plotted
  for tag, values in KNOWN.items():
    expected = [(i, (i + 1) * 8 * 24, float(np.float32(v))) for i, v in enumerate(values)]
    assert got[tag] == expected, tag
  assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]  # no temp left


def test_missing_tags_leave_their_panels_out(tmp_path: Path) -> None:
  runs = load_runs([fake_run(tmp_path / "run")])
  titles = [panel.title for panel, _ in present_panels(runs)]
  assert titles == [
    "Mean episode return",
    "Mean episode length",
    "Reward per group (per step)",
    "Upper-body (K_u) and hand errors",
    "Terminations (envs per reset)",
    "Discriminator outputs",
    "Learning rate, KL",
  ]
  only_return = load_runs([fake_run(tmp_path / "sparse", {"Train/mean_reward": [1.0]})])
  assert [p.title for p, _ in present_panels(only_return)] == ["Mean episode return"]
  # A curriculum's state (mjlab logs the terms' returns as Curriculum/<term>[/<key>]).
  ramps = {"Curriculum/upper_amplitude/amplitude": [0.1], "Curriculum/upper_action_ratio": [0.2]}
  ramped = load_runs([fake_run(tmp_path / "ramped", ramps)])
  assert [(p.title, tags) for p, tags in present_panels(ramped)] == [("Curricula", list(ramps))]


def test_several_runs_overlaid_with_their_names(tmp_path: Path) -> None:
  a = fake_run(tmp_path / "a")
  b = fake_run(tmp_path / "b", {"Train/mean_reward": [5.0, 6.0]}, envs=2)
  _, table = plot_runs([a, b], tmp_path / "both.png", x_axis="env-steps")
  rows = [r for r in read_csv(table) if r["tag"] == "Train/mean_reward"]
  assert [(r["run"], r["env_steps"], r["value"]) for r in rows] == [
    ("a", "192", "1.5"),
    ("a", "384", "2.25"),
    ("a", "576", "3.0"),
    ("b", "48", "5.0"),
    ("b", "96", "6.0"),
  ]
  _, table = plot_runs([a, b], tmp_path / "named.png", labels=("cwi", "no-mc"))
  assert {r["run"] for r in read_csv(table)} == {"cwi", "no-mc"}
  with pytest.raises(ValueError, match="1 labels for 2 run folders"):
    plot_runs([a, b], tmp_path / "x.png", labels=("one",))


def test_same_folder_names_are_told_apart_by_their_parent(tmp_path: Path) -> None:
  a = fake_run(tmp_path / "teacher" / "2026-01-01_00-00-00")
  b = fake_run(tmp_path / "student" / "2026-01-01_00-00-00")
  assert [r.label for r in load_runs([a, b])] == [
    "teacher/2026-01-01_00-00-00",
    "student/2026-01-01_00-00-00",
  ]


def test_a_resumed_run_keeps_the_last_value_of_a_repeated_iteration(tmp_path: Path) -> None:
  folder = tmp_path / "run"
  write_events(folder, {"Train/mean_reward": [1.0, 2.0, 3.0]})
  write_events(folder, {"Train/mean_reward": [20.0, 30.0, 40.0]}, start=1)
  assert len(list(folder.glob("events.out.tfevents.*"))) == 2
  assert read_scalars(folder)["Train/mean_reward"] == [(0, 1.0), (1, 20.0), (2, 30.0), (3, 40.0)]


def test_bad_inputs_name_what_is_wrong(tmp_path: Path) -> None:
  empty = tmp_path / "not_a_run"
  empty.mkdir()
  with pytest.raises(ValueError, match=r"not_a_run: no tensorboard event files"):
    plot_runs([empty], tmp_path / "c.png")
  with pytest.raises(FileNotFoundError, match="missing: no such run folder"):
    plot_runs([tmp_path / "missing"], tmp_path / "c.png")
  run = fake_run(tmp_path / "run")
  with pytest.raises(ValueError, match=r"--out .*c\.jpg: expected a file name ending in \.png"):
    plot_runs([run], tmp_path / "c.jpg")
  (run / "summary.json").unlink()
  with pytest.raises(ValueError, match=r"summary\.json: needs options\.num_envs"):
    plot_runs([run], tmp_path / "c.png", x_axis="env-steps")
  other = tmp_path / "other"
  write_events(other, {"Perf/total_fps": [100.0]})
  with pytest.raises(ValueError, match="none of the plotted tags"):
    plot_runs([other], tmp_path / "c.png")
  assert not list(tmp_path.glob("c.*"))  # nothing half-written


def test_plot_a_real_two_iteration_run(tmp_path: Path, oli_dataset: Path) -> None:
  from cwi.cli import main
  from cwi.scripts.train import run_training

  result = run_training(
    small_run(tmp_path / "logs", oli_dataset, max_iterations=2), log=lambda _: None
  )
  out = tmp_path / "curves.png"
  assert main(["plot", str(result.run_dir), "--out", str(out), "--x", "env-steps"]) == 0
  assert out.read_bytes().startswith(PNG_MAGIC)
  rows = read_csv(out.with_suffix(".csv"))
  tags = {r["tag"] for r in rows}
  # The teacher's value heads and its walking discriminator (4 envs x 4 steps an iteration).
  assert {"Loss/reward_loco", "Loss/reward_upper", "Loss/reward_style"} <= tags
  assert {"Loss/walk/d_expert", "Loss/walk/d_policy", "Loss/learning_rate"} <= tags
  for tag in ("Loss/reward_loco", "Loss/walk/d_expert"):
    points = [(r["iteration"], r["env_steps"]) for r in rows if r["tag"] == tag]
    assert points == [("0", "16"), ("1", "32")], tag
  assert all(np.isfinite(float(r["value"])) for r in rows)
