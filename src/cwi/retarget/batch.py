"""`cwi retarget`: many files, many cores, resumable, one bad file never stops the batch."""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cwi.files import write_json
from cwi.motion.load import MOTION_SUFFIXES

SUMMARY_FILE = "summary.json"


@dataclass(frozen=True)
class Job:
  source: Path
  output: Path


@dataclass
class JobResult:
  source: str
  output: str
  status: str
  """'done', 'skipped' (valid output already there) or 'failed'."""
  seconds: float = 0.0
  quality: dict[str, float] = field(default_factory=dict)
  error: str = ""


def parse_shard(text: str) -> tuple[int, int]:
  """'I/N' -> (I, N) with 0 <= I < N."""
  try:
    index, count = (int(x) for x in text.split("/"))
  except ValueError:
    raise ValueError(f"--shard must look like I/N (e.g. 0/4), got '{text}'") from None
  if not 0 <= index < count:
    raise ValueError(f"--shard {text}: need 0 <= I < N")
  return index, count


def find_jobs(inputs: Iterable[str | Path], out_dir: Path) -> list[Job]:
  """Motion files under `inputs` (files or folders, walked), each with its output path.

  An input folder's files keep their relative paths under `out_dir`; a file given directly lands
  in `out_dir` by name. Sorted, so shards and reruns see the same order.
  """
  jobs: dict[Path, Job] = {}
  for item in inputs:
    root = Path(item)
    if root.is_dir():
      files = sorted(p for p in root.rglob("*") if p.suffix.lower() in MOTION_SUFFIXES)
      for f in files:
        if f.name == SUMMARY_FILE or f.name.startswith("."):
          continue
        jobs[f.resolve()] = Job(f, out_dir / f.relative_to(root).with_suffix(".npz"))
    elif root.exists():
      jobs[root.resolve()] = Job(root, out_dir / root.with_suffix(".npz").name)
    else:
      raise FileNotFoundError(f"{root}: no such file or folder")
  for job in jobs.values():
    if job.output.resolve() == job.source.resolve():
      raise ValueError(f"{job.source}: the output would overwrite the input; choose another --out")
  return sorted(jobs.values(), key=lambda j: str(j.source))


def valid_output_quality(job: Job, robot: str) -> dict[str, float] | None:
  """The quality figures of an existing output that loads, is for this robot and was made from
  this source; None if there is no such output (missing, damaged, other robot or source)."""
  if not job.output.exists():
    return None
  from cwi.retarget.clip import load_clip_arrays

  try:
    arrays = load_clip_arrays(job.output)
  except Exception:
    return None
  meta = arrays["meta"]
  if meta.get("robot") != robot or meta.get("source", {}).get("path") != str(job.source):
    return None
  return arrays["quality"]


# Worker side: one pipeline per process, built on first use.
_PIPELINE: Any = None
_OPTIONS: dict[str, Any] = {}


def _init_worker(options: dict[str, Any]) -> None:
  global _PIPELINE, _OPTIONS
  import torch

  torch.set_num_threads(1)
  _OPTIONS = options
  _PIPELINE = None


def _run_job(job: Job) -> JobResult:
  global _PIPELINE
  start = time.perf_counter()
  try:
    from cwi.motion.load import load_human_motion
    from cwi.motion.presets import load_mapping
    from cwi.retarget.pipeline import RetargetPipeline

    if _PIPELINE is None:
      _PIPELINE = RetargetPipeline(_OPTIONS["robot"], fps=_OPTIONS["fps"])
    mapping = load_mapping(_OPTIONS["mapping"]) if _OPTIONS.get("mapping") else None
    motion = load_human_motion(job.source, mapping, _OPTIONS.get("body_models"))
    clip = _PIPELINE.retarget(motion)
    clip.save(job.output)
    return JobResult(
      str(job.source), str(job.output), "done", time.perf_counter() - start, clip.quality
    )
  except Exception as err:  # A bad file is reported and the batch goes on.
    message = str(err) if str(job.source) in str(err) else f"{job.source}: {err}"
    return JobResult(
      str(job.source), str(job.output), "failed", time.perf_counter() - start, error=message
    )


def run_batch(
  jobs: list[Job],
  robot: str,
  workers: int,
  fps: float,
  mapping: str | None = None,
  body_models: str | None = None,
  progress: bool = True,
) -> Iterator[JobResult]:
  """Run jobs (skipping valid outputs), yielding results as they finish."""
  todo = []
  for job in jobs:
    existing = valid_output_quality(job, robot)
    if existing is not None:
      yield JobResult(str(job.source), str(job.output), "skipped", quality=existing)
    else:
      todo.append(job)
  options = {"robot": robot, "fps": fps, "mapping": mapping, "body_models": body_models}
  from tqdm import tqdm

  bar = tqdm(total=len(todo), unit="clip", disable=not progress, file=sys.stderr)
  if workers <= 1 or len(todo) <= 1:
    _init_worker(options)
    for job in todo:
      result = _run_job(job)
      bar.update()
      yield result
  else:
    import multiprocessing as mp

    # One BLAS/OpenMP thread per process: the cores go to processes, not to tiny matrix products.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
      os.environ.setdefault(var, "1")
    context = mp.get_context("spawn")
    with context.Pool(min(workers, len(todo)), _init_worker, (options,)) as pool:
      for result in pool.imap_unordered(_run_job, todo):
        bar.update()
        yield result
  bar.close()


SUMMARY_COLUMNS = (
  ("frames", "frames", "{:.0f}"),
  ("key_error_mean_mm", "err mean mm", "{:.1f}"),
  ("key_error_max_mm", "err max mm", "{:.0f}"),
  ("joint_limit_violations", "limit viol", "{:.0f}"),
  ("joint_acc_p95", "acc p95 rad/s2", "{:.1f}"),
  ("foot_penetration_mm", "penetr mm", "{:.1f}"),
  ("stance_sole_height_max_mm", "stance max mm", "{:.1f}"),
  ("foot_skating_mm_per_step", "skate mm/step", "{:.2f}"),
)


MAX_SUMMARY_ROWS = 40
"""Above this many clips the table shows the worst ones (by mean key error) and column
statistics over all clips; summary.json always has every clip."""


def format_summary(results: list[JobResult], max_rows: int = MAX_SUMMARY_ROWS) -> str:
  """A plain-text table, one row per clip (or the worst and the statistics for large batches),
  failures with their reasons at the end."""
  measured = [r for r in results if r.quality]
  rows = sorted(results, key=lambda r: r.source)
  if len(rows) > max_rows:
    rows = sorted(measured, key=lambda r: -r.quality.get("key_error_mean_mm", 0.0))[:max_rows]
  name_width = max([len(Path(r.source).name) for r in rows] + [8])
  widths = [max(len(title), 6) for _, title, _ in SUMMARY_COLUMNS]
  header = f"{'clip':<{name_width}}  {'status':<7}" + "".join(
    f"  {title:>{w}}" for (_, title, _), w in zip(SUMMARY_COLUMNS, widths, strict=True)
  )
  lines = [header, "-" * len(header)]

  def row(label: str, status: str, values: dict[str, float]) -> str:
    cells = "".join(
      f"  {fmt.format(values[key]) if key in values else '-':>{w}}"
      for (key, _, fmt), w in zip(SUMMARY_COLUMNS, widths, strict=True)
    )
    return f"{label:<{name_width}}  {status:<7}{cells}"

  lines += [row(Path(r.source).name, r.status, r.quality) for r in rows]
  if len(results) > max_rows and measured:
    lines.append(
      f"(the {len(rows)} clips with the largest mean error of {len(results)}; all in summary.json)"
    )
    for label, reduce in (("mean", lambda v: sum(v) / len(v)), ("max", max)):
      stats = {
        key: reduce([r.quality[key] for r in measured if key in r.quality])
        for key, _, _ in SUMMARY_COLUMNS
      }
      lines.append(row(f"[{label}]", "", stats))
  counts = {s: sum(r.status == s for r in results) for s in ("done", "skipped", "failed")}
  frames = sum(r.quality.get("frames", 0) for r in results if r.status == "done")
  seconds = sum(r.seconds for r in results if r.status == "done")
  lines.append(
    f"{counts['done']} done, {counts['skipped']} skipped (valid output exists), "
    f"{counts['failed']} failed; {frames:.0f} frames in {seconds:.1f} s of worker time"
  )
  for r in results:
    if r.status == "failed":
      lines.append(f"FAILED {r.error}")
  return "\n".join(lines)


def write_summary(out_dir: Path, results: list[JobResult], extra: dict[str, Any]) -> Path:
  """summary.json in `out_dir`, written atomically (merged with earlier runs' entries)."""
  path = out_dir / SUMMARY_FILE
  entries: dict[str, Any] = {}
  if path.exists():
    try:
      entries = {e["source"]: e for e in json.loads(path.read_text()).get("clips", [])}
    except (OSError, ValueError, KeyError, TypeError):
      entries = {}
  for r in results:
    if r.status != "skipped" or r.source not in entries:
      entries[r.source] = r.__dict__
  clips = sorted(entries.values(), key=lambda e: e["source"])
  return write_json(path, {**extra, "clips": clips})
