"""`cwi retarget` as a batch: resumable, atomic, per-file failures reported, exit status."""

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from cwi.cli import main
from cwi.retarget.batch import find_jobs, parse_shard
from cwi.retarget.clip import MJLAB_KEYS, load_clip_arrays

from ..motion.bvh_factory import human_bvh


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
  root = tmp_path_factory.mktemp("mocap")
  (root / "sub").mkdir()
  human_bvh("cmu", unit="cmu_asf", axes="y_up", frames=120, fps=60.0).write(root / "good_a.bvh")
  human_bvh("mixamo", unit="cm", frames=90, fps=30.0).write(root / "sub" / "good_b.bvh")
  text = human_bvh("cmu", frames=60).text()
  (root / "truncated.bvh").write_text(text[: len(text) // 2])
  lines = text.splitlines()
  lines[-3] = " ".join(lines[-3].split()[:-1])  # one channel value missing in a frame
  (root / "wrong_channels.bvh").write_text("\n".join(lines) + "\n")
  (root / "nan.bvh").write_text(text.replace(lines[-1].split()[4], "nan", 1))
  (root / "zero_frames.bvh").write_text(
    text.split("MOTION")[0] + "MOTION\nFrames: 0\nFrame Time: 0.01\n"
  )
  unknown = human_bvh("custom", frames=30).write(root / "unknown_skeleton.bvh")
  assert unknown.exists()
  np.savez(root / "bad_shapes.npz", poses=np.zeros((10, 7)), trans=np.zeros((10, 3)))
  _write_amass_like(root / "sub" / "amass_walk.npz")
  return root


def _write_amass_like(path: Path, frames: int = 120, fps: float = 60.0) -> None:
  """An AMASS SMPL-H npz (approximate skeleton path): upright, arms lowered, drifting forward."""
  from scipy.spatial.transform import Rotation

  t = np.arange(frames) / fps
  poses = np.zeros((frames, 156))
  poses[:, :3] = Rotation.from_euler("x", 90, degrees=True).as_rotvec()
  poses[:, 16 * 3 + 2] = -1.2 + 0.3 * np.sin(np.pi * t)  # left shoulder about z: arm down
  poses[:, 17 * 3 + 2] = 1.2
  trans = np.stack([0.2 * t, np.zeros(frames), np.full(frames, 0.95)], axis=1)
  np.savez(
    path,
    poses=poses,
    trans=trans,
    betas=np.zeros(16),
    gender=np.array("male"),
    mocap_framerate=np.array(fps),
  )


BAD = {
  "truncated.bvh": "expected",
  "wrong_channels.bvh": "values, expected",
  "nan.bvh": "finite",
  "zero_frames.bvh": "Frames",
  "unknown_skeleton.bvh": "--mapping",
  "bad_shapes.npz": "poses",
}


def test_batch_reports_bad_files_and_keeps_going(inputs: Path, tmp_path: Path, capsys) -> None:
  out = tmp_path / "out"
  code = main(
    ["retarget", str(inputs), "--out", str(out), "--robot", "g1", "--workers", "2", "--quiet"]
  )
  printed = capsys.readouterr().out
  assert code == 1
  assert "3 done, 0 skipped" in printed and "6 failed" in printed
  for name, reason in BAD.items():
    line = next(x for x in printed.splitlines() if x.startswith("FAILED") and name in x)
    assert reason in line, line
    assert not (out / Path(name).with_suffix(".npz").name).exists()
  for produced in (out / "good_a.npz", out / "sub" / "good_b.npz", out / "sub" / "amass_walk.npz"):
    arrays = load_clip_arrays(produced)
    assert all(k in arrays for k in MJLAB_KEYS)
    assert arrays["meta"]["robot"] == "g1"
    assert arrays["quality"]["joint_limit_violations"] == 0
  assert not list(out.rglob("*.tmp")), "temporary files left behind"
  summary = json.loads((out / "summary.json").read_text())
  assert {Path(c["source"]).name for c in summary["clips"] if c["status"] == "failed"} == set(BAD)

  # Rerun: valid outputs are skipped, failures are tried again.
  code = main(
    ["retarget", str(inputs), "--out", str(out), "--robot", "g1", "--workers", "1", "--quiet"]
  )
  printed = capsys.readouterr().out
  assert code == 1 and "0 done, 3 skipped" in printed

  # A corrupt output (e.g. a killed run) is not taken for a valid one.
  (out / "good_a.npz").write_bytes(b"not an npz")
  main(["retarget", str(inputs / "good_a.bvh"), "--out", str(out), "--robot", "g1", "--quiet"])
  assert "1 done" in capsys.readouterr().out
  load_clip_arrays(out / "good_a.npz")


def test_only_good_files_exit_zero(inputs: Path, tmp_path: Path, capsys) -> None:
  code = main(["retarget", str(inputs / "good_a.bvh"), "--out", str(tmp_path), "--quiet"])
  assert code == 0, capsys.readouterr()
  assert load_clip_arrays(tmp_path / "good_a.npz")["meta"]["robot"] == "oli"


def test_clip_loads_in_mjlab_motion_loader(inputs: Path, tmp_path: Path) -> None:
  torch = pytest.importorskip("torch")
  from mjlab.tasks.tracking.mdp.commands import MotionLoader

  assert main(["retarget", str(inputs / "good_a.bvh"), "--out", str(tmp_path), "--quiet"]) == 0
  arrays = load_clip_arrays(tmp_path / "good_a.npz")
  names = list(arrays["body_names"])
  index = torch.tensor([names.index("base_link"), names.index("left_hand_manip")])
  loader = MotionLoader(str(tmp_path / "good_a.npz"), index)
  assert loader.body_pos_w.shape == (arrays["joint_pos"].shape[0], 2, 3)
  assert loader.joint_pos.shape[1] == 31


def test_shards_split_the_sorted_files(inputs: Path, tmp_path: Path) -> None:
  jobs = find_jobs([inputs], tmp_path)
  shards = [jobs[i::3] for i in range(3)]
  assert sorted(j.source for s in shards for j in s) == sorted(j.source for j in jobs)
  assert parse_shard("1/3") == (1, 3)
  for bad in ("3/3", "x", "1/0"):
    with pytest.raises(ValueError, match="shard"):
      parse_shard(bad)


def test_output_may_not_overwrite_input(inputs: Path) -> None:
  with pytest.raises(ValueError, match="overwrite"):
    find_jobs([inputs / "bad_shapes.npz"], inputs)


def test_large_batches_show_the_worst_clips_and_statistics() -> None:
  from cwi.retarget.batch import SUMMARY_COLUMNS, JobResult, format_summary

  def quality(error: float) -> dict[str, float]:
    return {key: 1.0 for key, _, _ in SUMMARY_COLUMNS} | {"key_error_mean_mm": error}

  results = [JobResult(f"/in/c{i:02d}.bvh", "", "done", 1.0, quality(float(i))) for i in range(30)]
  results.append(JobResult("/in/bad.bvh", "", "failed", error="/in/bad.bvh: broken"))
  text = format_summary(results, max_rows=3)
  rows = [line.split()[0] for line in text.splitlines()[2:5]]
  assert rows == ["c29.bvh", "c28.bvh", "c27.bvh"]
  assert "[mean]" in text and "[max]" in text and "FAILED /in/bad.bvh: broken" in text
  mean_row = next(line for line in text.splitlines() if line.startswith("[mean]"))
  assert "14.5" in mean_row  # mean of 0..29


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers are forked on Linux only")
def test_forked_workers_start_with_the_parents_pipeline(
  inputs: Path, tmp_path: Path, monkeypatch
) -> None:
  """Spawned workers each imported torch and mjlab and built the robot again (about 8 s each);
  on Linux the parent builds it once and the forked workers inherit it."""
  from cwi.retarget import batch
  from cwi.retarget.pipeline import RetargetPipeline

  builds = tmp_path / "builds.txt"
  real_init = RetargetPipeline.__init__

  def counting_init(self, *args, **kwargs) -> None:
    with builds.open("a") as f:
      f.write(f"{os.getpid()}\n")
    real_init(self, *args, **kwargs)

  monkeypatch.setattr(RetargetPipeline, "__init__", counting_init)
  monkeypatch.setattr(batch, "_PIPELINE", None)
  jobs = find_jobs([inputs / "good_a.bvh", inputs / "sub" / "good_b.bvh"], tmp_path / "out")
  results = list(batch.run_batch(jobs, "g1", workers=2, fps=50.0, progress=False))
  assert [r.status for r in results] == ["done", "done"], [r.error for r in results]
  assert builds.read_text().split() == [str(os.getpid())]


def _thread_counts(job) -> object:
  """A stand-in job: the largest BLAS / OpenMP thread pool this worker would use."""
  from threadpoolctl import threadpool_info

  from cwi.retarget.batch import JobResult

  threads = max(pool["num_threads"] for pool in threadpool_info())
  return JobResult(str(job.source), str(job.output), "done", quality={"threads": threads})


def test_each_worker_uses_one_blas_thread(inputs: Path, tmp_path: Path, monkeypatch) -> None:
  """Forked workers inherit the parent's BLAS pools (two threads each here): with two workers on
  two cores the CMU batch took 12x the worker time until each worker was limited to one."""
  from cwi.retarget import batch

  monkeypatch.setattr(batch, "_run_job", _thread_counts)
  jobs = find_jobs([inputs / "good_a.bvh", inputs / "sub" / "good_b.bvh"], tmp_path / "out")
  results = list(batch.run_batch(jobs, "g1", workers=2, fps=50.0, progress=False))
  assert [r.quality["threads"] for r in results] == [1, 1]
