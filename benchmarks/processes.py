"""Training throughput of one `cwi train` process against several under torchrun, same machine.

  python benchmarks/processes.py --dataset oli_dataset --num-envs 256 --iterations 4
  python benchmarks/processes.py --dataset oli_dataset --num-envs 256 --nproc 2 --out p.json

Runs `cwi train teacher` once with `--num-envs N` in one process, then under `torchrun
--standalone --nproc-per-node P` with N / P envs per rank (the same total), each for
`--iterations` iterations, and reads rank 0's "Iteration time" lines (rsl_rl's logger: collection
plus learning, the ranks wait for each other in the gradient all-reduce). Env-steps per second of
wall time = N x num_steps_per_env / iteration time, over the iterations after the first (kernel
compilation). On a CPU, mjlab keeps about one core busy (its Warp kernels run on one thread), so
two processes on two cores may nearly double the throughput; the ratio says whether they do.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ITERATION_TIME = re.compile(r"Iteration time:\s*([\d.]+)s")
ANSI = re.compile(r"\x1b\[[0-9;]*m")


def iteration_times(argv: list[str]) -> list[float]:
  run = subprocess.run(argv, capture_output=True, text=True, check=False)
  out = ANSI.sub("", run.stdout + run.stderr)
  if run.returncode != 0:
    raise SystemExit(f"{' '.join(argv)}: exit {run.returncode}\n{out[-3000:]}")
  return [float(m) for m in ITERATION_TIME.findall(out)]


def main() -> dict:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument("--dataset", required=True)
  p.add_argument("--num-envs", type=int, default=256, help="total over the processes")
  p.add_argument("--nproc", type=int, default=2)
  p.add_argument("--iterations", type=int, default=4)
  p.add_argument("--num-steps-per-env", type=int, default=24)
  p.add_argument("--device", default="cpu")
  p.add_argument("--out", type=Path)
  args = p.parse_args()
  if args.num_envs % args.nproc:
    p.error("--num-envs must be a multiple of --nproc")
  rows = []
  with tempfile.TemporaryDirectory() as logs:
    for nproc in (1, args.nproc):
      train = ["train", "teacher", "--dataset", args.dataset, "--device", args.device]
      train += ["--num-envs", str(args.num_envs // nproc), "--max-iterations", str(args.iterations)]
      train += ["--num-steps-per-env", str(args.num_steps_per_env), "--log-root", logs]
      train += ["--save-interval", "100000"]
      if nproc == 1:
        argv = [sys.executable, "-m", "cwi", *train]
      else:
        argv = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
        argv += ["--nproc-per-node", str(nproc), "-m", "cwi", *train]
      times = iteration_times(argv)
      steady = times[1:] or times
      seconds = statistics.median(steady)
      rows.append(
        {
          "processes": nproc,
          "envs_per_process": args.num_envs // nproc,
          "iteration_s": times,
          "median_iteration_s": seconds,
          "env_steps_per_s": args.num_envs * args.num_steps_per_env / seconds,
        }
      )
      print(
        f"{nproc} process(es) x {args.num_envs // nproc} envs: {seconds:.2f} s / iteration, "
        f"{rows[-1]['env_steps_per_s']:.0f} env-steps/s"
      )
  result = {
    "num_envs_total": args.num_envs,
    "rows": rows,
    "speedup": rows[0]["median_iteration_s"] / rows[1]["median_iteration_s"],
  }
  print(f"speed-up of {args.nproc} processes: {result['speedup']:.2f}x")
  if args.out:
    args.out.write_text(json.dumps(result, indent=2) + "\n")
  return result


if __name__ == "__main__":
  main()
