"""`cwi retarget`: many files, many cores, resumable, one bad file never stops the batch."""

from __future__ import annotations

import contextlib
import errno
import glob
import json
import os
import signal
import stat
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cwi.files import write_json
from cwi.motion.load import MOTION_SUFFIXES

if TYPE_CHECKING:
  from cwi.retarget.pipeline import RetargetPipeline

SUMMARY_FILE = "summary.json"
STALE_SUMMARY_S = 60.0
"""A temporary summary file older than this was left by a killed run."""


@dataclass(frozen=True)
class Job:
  source: Path
  output: Path
  error: str = ""
  """Why the source cannot be read at all (a symlink loop, a missing path, ...): the job is then
  reported as failed without starting any work."""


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


def check_out_dir(out_dir: Path) -> None:
  """Refuse an `--out` that cannot become a folder of outputs, before any clip is solved."""
  if out_dir.is_symlink() and not out_dir.exists():
    raise ValueError(f"--out {out_dir}: a broken symbolic link, expected a folder")
  probe = out_dir
  while not probe.exists() and probe.parent != probe:
    probe = probe.parent
  if not probe.is_dir():
    where = "exists" if probe == out_dir else f"is inside {probe}, which exists"
    raise ValueError(f"--out {out_dir}: {where} and is not a folder; expected a folder")
  if not os.access(probe, os.W_OK | os.X_OK):
    raise ValueError(f"--out {out_dir}: {probe} is not writable")


def _reason(err: OSError | RuntimeError) -> str:
  if isinstance(err, OSError) and err.errno == errno.ELOOP:
    return "a symbolic link loop"
  if isinstance(err, FileNotFoundError):
    return "no such file or folder"
  return getattr(err, "strerror", None) or str(err)


def _walk(root: Path) -> Iterator[tuple[Path, str]]:
  """(motion file, '') under `root`, following symbolic links to folders once each (a link back
  up the tree is not walked again); (folder, reason) for a folder that cannot be listed."""
  unreadable: list[tuple[Path, str]] = []
  seen: set[str] = set()

  def failed(err: OSError) -> None:
    unreadable.append((Path(err.filename), f"cannot list the folder ({_reason(err)})"))

  for folder, subfolders, files in os.walk(root, onerror=failed, followlinks=True):
    real = os.path.realpath(folder)
    if real in seen:
      subfolders.clear()
      continue
    seen.add(real)
    subfolders.sort()
    for name in sorted(files):
      path = Path(folder, name)
      if path.suffix.lower() in MOTION_SUFFIXES and name != SUMMARY_FILE and name[0] != ".":
        yield path, ""
  yield from unreadable


def _identity(path: Path) -> tuple[tuple[int, int] | str, str]:
  """The file's identity (device, inode: the same for every path to it, links included) and ''
  or, for a path that is no readable file, the absolute path and the reason."""
  try:
    info = path.stat()
  except (OSError, RuntimeError) as err:
    return os.path.abspath(path), _reason(err)
  if not stat.S_ISREG(info.st_mode):
    return os.path.abspath(path), "not a regular file"
  return (info.st_dev, info.st_ino), ""


def find_jobs(inputs: Iterable[str | Path], out_dir: Path) -> list[Job]:
  """Motion files under `inputs` (files or folders, walked), each with its output path.

  `out_dir` is checked first. An input folder's files keep their relative paths under `out_dir`;
  a file given directly lands in `out_dir` by name. A file reached by several paths (links, the
  same folder given twice) is one job, under the first path. A path that cannot be read (missing,
  a symbolic link loop) is a job that fails, so the rest of the batch still runs. Sorted, so
  shards and reruns see the same order.
  """
  check_out_dir(out_dir)
  jobs: dict[tuple[int, int] | str, Job] = {}
  outputs: dict[Path, Path] = {}
  for item in inputs:
    root = Path(item)
    if root.is_dir():
      found = [(f, e, out_dir / f.relative_to(root).with_suffix(".npz")) for f, e in _walk(root)]
    else:
      found = [(root, "", out_dir / root.with_suffix(".npz").name)]
    for source, error, output in found:
      key, reason = _identity(source)
      if key in jobs:
        continue
      error = error or reason
      if not error and output in outputs:
        error = f"its output {output} is also the output of {outputs[output]}; rename one"
      outputs.setdefault(output, source)
      jobs[key] = Job(source, output, f"{source}: {error}" if error else "")
  for job in jobs.values():
    if not job.error and job.output.resolve() == job.source.resolve():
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


def remove_stale_temp_files(jobs: Iterable[Job]) -> list[Path]:
  """Delete the temporary files a killed run left next to these jobs' outputs (a death between
  write and rename); each job belongs to one shard, so no live run is writing them."""
  removed = []
  for job in jobs:
    pattern = f".{glob.escape(job.output.name)}.*.tmp"
    for stale in job.output.parent.glob(pattern) if job.output.parent.is_dir() else ():
      stale.unlink(missing_ok=True)
      removed.append(stale)
  return removed


# Worker side: one pipeline per process, built on first use.
_PIPELINE: RetargetPipeline | None = None
_OPTIONS: dict[str, Any] = {}
_PR_SET_PDEATHSIG = 1
PARENT_POLL_S = 0.5
"""How often a worker checks that its parent is alive (where the kernel cannot tell it)."""


def die_with_parent(parent_pid: int) -> None:
  """End this process when `parent_pid` ends: a killed `cwi retarget` must not leave workers
  solving for nobody. Linux delivers SIGKILL on the parent's death (prctl); elsewhere, and for a
  parent gone before that call, a daemon thread polls the parent id."""
  if sys.platform.startswith("linux"):
    import ctypes
    import ctypes.util

    try:
      libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
      libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
      pass  # The polling thread below still ends the worker.
  if os.getppid() != parent_pid:
    os._exit(1)

  def watch() -> None:
    while os.getppid() == parent_pid:
      time.sleep(PARENT_POLL_S)
    os._exit(1)

  threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _init_worker(options: dict[str, Any]) -> None:
  global _OPTIONS
  if "parent_pid" in options:
    die_with_parent(options["parent_pid"])
    # Ctrl-C reaches every process of the terminal's group: the parent stops the workers, and
    # workers that also took it would each print a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
  from threadpoolctl import threadpool_limits

  # One thread per worker: the cores go to processes, not to tiny matrix products. A forked
  # worker inherits the parent's BLAS / OpenMP pools, sized before any variable here was set.
  # Retargeting runs without torch; smplx (AMASS with body models) imports it later, under the
  # OMP_NUM_THREADS=1 that `run_batch` sets.
  if "torch" in sys.modules:
    sys.modules["torch"].set_num_threads(1)
  threadpool_limits(1)
  _OPTIONS = options


def _pipeline() -> RetargetPipeline:
  """This process's pipeline for the batch's robot and rate: built on first use, or inherited
  from the parent (forked workers)."""
  global _PIPELINE
  from cwi.retarget.pipeline import RetargetPipeline as Pipeline

  robot, fps = _OPTIONS["robot"], _OPTIONS["fps"]
  if _PIPELINE is None or (_PIPELINE.robot_name, _PIPELINE.fps) != (robot, fps):
    _PIPELINE = Pipeline(robot, fps=fps)
  return _PIPELINE


def _build_before_fork(options: dict[str, Any]) -> None:
  """Build the pipeline in this (the parent) process, so that forked workers start with it:
  importing the stack (then with torch and mjlab) and building the robot took each spawned
  worker about 8 s. A pipeline that cannot be built is left to the workers, whose every job then
  reports why."""
  global _OPTIONS
  _OPTIONS = options
  with contextlib.suppress(Exception):  # reported per job by the workers, as without a fork
    _pipeline()


def _run_job(job: Job) -> JobResult:
  start = time.perf_counter()
  try:
    from cwi.motion.load import load_human_motion
    from cwi.motion.presets import load_mapping

    pipeline = _pipeline()
    mapping = load_mapping(_OPTIONS["mapping"]) if _OPTIONS.get("mapping") else None
    motion = load_human_motion(job.source, mapping, _OPTIONS.get("body_models"))
    clip = pipeline.retarget(motion)
    clip.save(job.output)
    return JobResult(
      str(job.source), str(job.output), "done", time.perf_counter() - start, clip.quality
    )
  except Exception as err:  # A bad file is reported and the batch goes on.
    message = str(err) if str(job.source) in str(err) else f"{job.source}: {err}"
    return JobResult(
      str(job.source), str(job.output), "failed", time.perf_counter() - start, error=message
    )


def _source_size(job: Job) -> int:
  try:
    return job.source.stat().st_size
  except OSError:
    return 0  # the worker reports what is wrong with it


EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT), as shells report it."""


def run_batch(
  jobs: list[Job],
  robot: str,
  workers: int,
  fps: float,
  mapping: str | None = None,
  body_models: str | None = None,
  progress: bool = True,
) -> Iterator[JobResult]:
  """Run jobs (skipping valid outputs), yielding results as they finish.

  Ctrl-C stops the workers, prints one line and exits with status 130 (`SystemExit`): finished
  clips are kept, so a rerun resumes.
  """
  remove_stale_temp_files(j for j in jobs if not j.error)
  todo = []
  for job in jobs:
    if job.error:
      yield JobResult(str(job.source), str(job.output), "failed", error=job.error)
      continue
    existing = valid_output_quality(job, robot)
    if existing is not None:
      yield JobResult(str(job.source), str(job.output), "skipped", quality=existing)
    else:
      todo.append(job)
  # Longest first (file size stands for frames): a long clip started last would leave one worker
  # solving it alone at the end (CMU 13_29, 1913 frames, was the last of 16 clips to finish).
  todo.sort(key=_source_size, reverse=True)
  options = {"robot": robot, "fps": fps, "mapping": mapping, "body_models": body_models}
  from tqdm import tqdm

  bar = tqdm(total=len(todo), unit="clip", disable=not progress, file=sys.stderr)
  try:
    if workers <= 1 or len(todo) <= 1:
      _init_worker(options)
      for job in todo:
        result = _run_job(job)
        bar.update()
        yield result
    else:
      import multiprocessing as mp

      # Spawned workers read these when they load BLAS / OpenMP (forked ones: `_init_worker`).
      for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
      options["parent_pid"] = os.getpid()
      # Linux forks the workers from a parent that built the pipeline (start-up in milliseconds);
      # elsewhere fork is unsafe (macOS) or missing, and each spawned worker builds its own.
      fork = sys.platform.startswith("linux")
      torch = sys.modules.get("torch") if fork else None  # loaded by the caller, not by us
      if torch is not None:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # no OpenMP thread team in the parent to fork
      if fork:
        _build_before_fork(options)
      context = mp.get_context("fork" if fork else "spawn")
      try:
        # Leaving the block terminates the pool, on Ctrl-C too.
        with context.Pool(min(workers, len(todo)), _init_worker, (options,)) as pool:
          for result in pool.imap_unordered(_run_job, todo):
            bar.update()
            yield result
      finally:
        if torch is not None:
          torch.set_num_threads(threads)
  except KeyboardInterrupt:
    bar.close()
    print(
      f"interrupted: {bar.n} of {len(todo)} clips done this run, workers stopped; run the same "
      f"command again to resume",
      file=sys.stderr,
    )
    raise SystemExit(EXIT_INTERRUPTED) from None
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
  # A summary is written in milliseconds: an older temporary one is left by a killed run.
  for stale in out_dir.glob(f".{SUMMARY_FILE}.*.tmp") if out_dir.is_dir() else ():
    with contextlib.suppress(OSError):
      if time.time() - stale.stat().st_mtime > STALE_SUMMARY_S:
        stale.unlink()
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
