"""Retargeting throughput and quality on the shared CMU clips (run: python benchmarks/retarget.py).

Reports output frames per second (50 Hz output; parsing, targets, solve, FK and velocities all
counted, file writing excluded) for one process on the issue's five reference clips, and for the
whole 16-clip set through the batch runner with one worker per core. The reference ("the peer to
beat") is GMR's figure on the same five clips measured on this machine and quoted in issue 3:
208 frames/s in one process; it is not re-run here (GMR is not a dependency).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

GMR_FRAMES_PER_S = 208.0
REFERENCE_CLIPS = ("07_01", "09_12", "13_29", "02_05", "13_26")
DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap" / "cmu_bvh"


def single_process(data: Path, robot: str) -> None:
  from cwi.motion.load import load_human_motion
  from cwi.retarget.pipeline import RetargetPipeline

  pipeline = RetargetPipeline(robot)
  pipeline.retarget(load_human_motion(data / "07_01.bvh"))  # warm-up (torch, caches)
  frames, seconds = 0, 0.0
  print(f"\n{robot}: one process, reference clips")
  print(
    f"{'clip':<6} {'frames':>6} {'s':>6} {'fps':>6} {'err mm':>7} {'viol':>4} "
    f"{'acc p95':>7} {'pen mm':>6} {'stance max mm':>13} {'skate mm':>8}"
  )
  for name in REFERENCE_CLIPS:
    start = time.perf_counter()
    clip = pipeline.retarget(load_human_motion(data / f"{name}.bvh"))
    clip.joint_vel(), clip.body_ang_vel_w()
    elapsed = time.perf_counter() - start
    q = clip.quality
    frames += clip.num_frames
    seconds += elapsed
    print(
      f"{name:<6} {clip.num_frames:>6} {elapsed:>6.2f} {clip.num_frames / elapsed:>6.0f} "
      f"{q['key_error_mean_mm']:>7.1f} {q['joint_limit_violations']:>4} "
      f"{q['joint_acc_p95']:>7.1f} {q['foot_penetration_mm']:>6.1f} "
      f"{q['stance_sole_height_max_mm']:>13.1f} {q['foot_skating_mm_per_step']:>8.2f}"
    )
  fps = frames / seconds
  print(
    f"total {frames} frames in {seconds:.2f} s: {fps:.0f} frames/s "
    f"= {fps / GMR_FRAMES_PER_S:.1f}x GMR's {GMR_FRAMES_PER_S:.0f} (issue 3, same machine)"
  )


def batch(data: Path, robot: str, workers: int) -> None:
  from cwi.retarget.batch import find_jobs, run_batch

  with tempfile.TemporaryDirectory() as out:
    jobs = find_jobs([data], Path(out))
    start = time.perf_counter()
    results = list(run_batch(jobs, robot, workers, 50.0, progress=False))
    elapsed = time.perf_counter() - start
  frames = sum(r.quality.get("frames", 0) for r in results)
  failed = [r for r in results if r.status == "failed"]
  # Worker time excludes process start-up (importing torch and mujoco, building the robot):
  # what a corpus of thousands of clips sees per core.
  busy = sum(r.seconds for r in results) / workers
  print(
    f"\n{robot}: batch of {len(jobs)} clips, {workers} workers: {frames} frames in "
    f"{elapsed:.1f} s wall (process start-up and file writing included): "
    f"{frames / elapsed:.0f} frames/s; steady state {frames / busy:.0f} frames/s; "
    f"{len(failed)} failed"
  )


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
  parser.add_argument("--robots", nargs="+", default=["g1", "oli"])
  parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
  args = parser.parse_args()
  if not args.data.is_dir():
    raise SystemExit(f"{args.data}: no such folder (the shared CMU clips)")
  for robot in args.robots:
    single_process(args.data, robot)
    batch(args.data, robot, args.workers)


if __name__ == "__main__":
  main()
