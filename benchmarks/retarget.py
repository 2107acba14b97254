"""Retargeting throughput and quality on the shared CMU clips (run: python benchmarks/retarget.py).

Reports output frames per second (50 Hz output; parsing, targets, solve, FK and velocities all
counted, file writing excluded) for one process on the issue's five reference clips, and for the
whole 16-clip set through the batch runner with one worker per core. The reference ("the peer to
beat") is GMR's figure on the same five clips measured on this machine and quoted in issue 3:
208 frames/s in one process; it is not re-run here (GMR is not a dependency).

`--clips DIR` instead measures smoothness and ground contact of clips already written (e.g. by
`cwi retarget` of two code versions, to compare them): per clip max and p95 |joint acceleration|
(and where the max is: which joint, how far from a stance switch), the largest frame-to-frame
vertical jump of the ankle targets at stance switches (within a frame of one) and anywhere, and
the true lowest point of the feet's collision geometry (`robot_points.FootGeometry`) with the
share of foot frames below the ground.
"""

from __future__ import annotations

import argparse
import json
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


def clip_quality(clip_dir: Path, robot: str) -> dict[str, dict[str, float]]:
  """Smoothness and ground figures of every RobotClip under `clip_dir` (see the module doc)."""
  import numpy as np

  from cwi.geometry import wxyz_to_matrix
  from cwi.motion.human import SIDES
  from cwi.retarget.clip import load_clip_arrays
  from cwi.retarget.robot_points import KEY_POINT_ROLES, RobotPoints
  from cwi.robots import get_robot

  points = RobotPoints(get_robot(robot))
  ankles = [KEY_POINT_ROLES.index(f"{s}_ankle") for s in SIDES]
  out: dict[str, dict[str, float]] = {}
  print(f"\n{robot}: clips in {clip_dir}")
  print(
    f"{'clip':<6} {'acc max':>8} {'acc p95':>7} {'at switch':>9} {'max joint':>26} "
    f"{'to switch':>9} "
    f"{'ankle dz mm':>11} {'(any)':>6} {'foot min mm':>11} {'below %':>7}"
  )
  for path in sorted(clip_dir.rglob("*.npz")):
    clip = load_clip_arrays(path)
    fps = float(clip["fps"])
    q = clip["joint_pos"].astype(np.float64)
    acc = np.abs(np.diff(q, n=2, axis=0)) * fps**2
    frame, joint = np.unravel_index(np.argmax(acc), acc.shape)
    contact = clip["contact"]
    switches = np.flatnonzero((np.diff(contact.astype(int), axis=0) != 0).any(axis=1))
    # acc[i] is centred on frame i + 1; a switch at i is between frames i and i + 1.
    to_switch = int(np.abs(switches - frame).min()) if len(switches) else -1
    # Vertical only: the human foot is nearly still at a switch, while a swing ankle moves by
    # several centimetres per frame horizontally anyway.
    # The largest acceleration within two frames of a switch (acc[i] is centred on frame i + 1).
    at_switch = np.zeros(len(acc), dtype=bool)
    for d in range(-2, 2):
      at_switch[np.clip(switches + d, 0, len(acc) - 1)] = True
    target_z = clip["target_points"][:, ankles, 2].astype(np.float64)
    jump = np.abs(np.diff(target_z, axis=0))
    near = np.zeros(len(jump), dtype=bool)
    for d in (-1, 0, 1):
      near[np.clip(switches + d, 0, len(jump) - 1)] = True
    body_pos = clip["body_pos_w"].astype(np.float64)
    body_rot = wxyz_to_matrix(clip["body_quat_w"].astype(np.float64))
    lowest = points.lowest_foot_points(body_pos, body_rot)[..., 2]
    row = {
      "acc_max": float(acc.max()),
      "acc_p95": float(np.percentile(acc, 95)),
      "acc_max_at_switch": float(acc[at_switch].max()) if at_switch.any() else 0.0,
      "acc_max_joint": str(clip["joint_names"][joint]),
      "acc_max_frames_to_switch": to_switch,
      "ankle_target_jump_at_switch_mm": float(jump[near].max() * 1000.0) if near.any() else 0.0,
      "ankle_target_jump_mm": float(jump.max() * 1000.0),
      "foot_geometry_min_mm": float(lowest.min() * 1000.0),
      "foot_frames_below_ground": float((lowest < -1e-6).mean()),
    }
    out[path.stem] = row
    print(
      f"{path.stem:<6} {row['acc_max']:>8.0f} {row['acc_p95']:>7.1f} "
      f"{row['acc_max_at_switch']:>9.0f} "
      f"{row['acc_max_joint']:>26} "
      f"{to_switch:>9} {row['ankle_target_jump_at_switch_mm']:>11.1f} "
      f"{row['ankle_target_jump_mm']:>6.1f} "
      f"{row['foot_geometry_min_mm']:>11.2f} {100 * row['foot_frames_below_ground']:>7.1f}"
    )
  return out


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
  parser.add_argument("--robots", nargs="+", default=["g1", "oli"])
  parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
  parser.add_argument("--clips", type=Path, help="measure the clips under DIR/<robot>/ instead")
  parser.add_argument("--json", type=Path, help="with --clips: also write the figures here")
  args = parser.parse_args()
  if args.clips is not None:
    figures = {robot: clip_quality(args.clips / robot, robot) for robot in args.robots}
    if args.json is not None:
      args.json.write_text(json.dumps(figures, indent=1))
    return
  if not args.data.is_dir():
    raise SystemExit(f"{args.data}: no such folder (the shared CMU clips)")
  for robot in args.robots:
    single_process(args.data, robot)
    batch(args.data, robot, args.workers)


if __name__ == "__main__":
  main()
