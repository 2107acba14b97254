"""Real-time factor of `cwi sim2sim` on one CPU core (target: at least 1).

  python benchmarks/sim2sim_rtf.py                         # trains + exports a throwaway student
  python benchmarks/sim2sim_rtf.py --export runs/export    # an existing `cwi export` folder
  python benchmarks/sim2sim_rtf.py --duration 60 --core 1 --out rtf.json

The process is pinned to one core (`--core`; torch and onnxruntime to one thread). Without
`--export`, a one-iteration RL-only student of Oli on the synthetic dataset is trained and
exported into a temporary folder first (about a minute; a policy of the real size, so the ONNX
cost is the real one; an untrained policy falls often, and every fall resets the robot, so the
contact-rich part of the physics is exercised too). Each setting runs headless for `--duration`
simulated seconds, `--repeats` times; the figure is sim time / wall time of the loop (policy,
observation, physics, logging; the log file write and the setup excluded), median and worst.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import warnings
from pathlib import Path

warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*", category=FutureWarning)

TARGET_RTF = 1.0
SETTINGS = {
  "clean": {},
  "noise+latency": {"noise": "uniform", "obs_latency_steps": 2, "action_latency_steps": 1},
}


def throwaway_export(root: Path) -> Path:
  from cwi.deploy.export import ExportOptions, export_policy
  from cwi.env.data import ensure_synthetic_dataset
  from cwi.learning.options import TrainOptions
  from cwi.scripts.train import run_training

  dataset = ensure_synthetic_dataset("oli", root / "dataset")
  run = run_training(
    TrainOptions(
      stage="student",
      distillation="rl",
      num_envs=4,
      max_iterations=1,
      num_steps_per_env=4,
      dataset=str(dataset),
      log_root=str(root / "logs"),
      save_interval=1,
    ),
    log=lambda _: None,
  )
  out = root / "export"
  export_policy(
    ExportOptions(checkpoint=str(run.checkpoint), out=str(out), dataset=str(dataset)),
    log=lambda _: None,
  )
  return out


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--export", help="a `cwi export` folder (default: train a throwaway one)")
  parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
  parser.add_argument("--repeats", type=int, default=3)
  parser.add_argument("--core", type=int, default=0, help="the CPU core to pin to")
  parser.add_argument("--out", help="write the figures as JSON here")
  args = parser.parse_args()
  if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {args.core})
  import torch

  torch.set_num_threads(1)
  from cwi.deploy.sim2sim import Sim2simOptions, run_sim2sim

  with tempfile.TemporaryDirectory() as tmp:
    export = Path(args.export) if args.export else throwaway_export(Path(tmp))
    results = {}
    for name, extra in SETTINGS.items():
      rtfs, falls = [], 0
      for _ in range(args.repeats):
        summary = run_sim2sim(
          Sim2simOptions(
            export=str(export),
            duration_s=args.duration,
            continue_after_fall=True,
            quiet=True,
            log_file=str(Path(tmp) / "log.json"),
            **extra,
          ),
          log=lambda _: None,
        )
        rtfs.append(summary["real_time_factor"])
        falls += len(summary["falls"])
      results[name] = {
        "median": statistics.median(rtfs),
        "worst": min(rtfs),
        "runs": rtfs,
        "falls": falls,
      }
      print(
        f"{name:<14} real-time factor {statistics.median(rtfs):7.1f} (worst {min(rtfs):.1f}) "
        f"over {args.repeats} x {args.duration:.0f} s on core {args.core}; {falls} falls"
      )
  worst = min(r["worst"] for r in results.values())
  verdict = "ok" if worst >= TARGET_RTF else "BELOW TARGET"
  print(f"worst real-time factor {worst:.1f} (target >= {TARGET_RTF:.0f}): {verdict}")
  if args.out:
    Path(args.out).write_text(json.dumps({"target": TARGET_RTF, "results": results}, indent=2))


if __name__ == "__main__":
  main()
