"""A stand-in for `cwi.retarget.batch._run_job` in process tests: says it started (a marker file
next to the output), then works for a minute, so a test can act while every worker is busy."""

from __future__ import annotations

import time
from pathlib import Path

MARKER_SUFFIX = ".started"


def run(job) -> None:
  job.output.parent.mkdir(parents=True, exist_ok=True)
  Path(f"{job.output}{MARKER_SUFFIX}").write_text("")
  time.sleep(60.0)


def cli(argv: list[str]) -> int:
  """`cwi` with the stand-in job: the parent a process test starts."""
  from cwi.cli import main
  from cwi.retarget import batch

  batch._run_job = run
  return main(argv)


def batch(inputs: str, out: str) -> int:
  """`run_batch` with the stand-in job and two workers, without the CLI's imports."""
  from cwi.retarget import batch

  batch._run_job = run
  jobs = batch.find_jobs([inputs], Path(out))
  return len(list(batch.run_batch(jobs, "g1", workers=2, fps=50.0, progress=False)))
