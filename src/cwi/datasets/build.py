"""`build_dataset` (what `cwi dataset build` runs): M_u, the M_l libraries and the report from a
clips folder, into one dataset folder."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cwi.datasets.clips import CLIP_SUFFIX, DATASET_FILE, find_clips
from cwi.datasets.library import atomic_folder
from cwi.files import write_json

if TYPE_CHECKING:
  from cwi.datasets.lower import Kind


@dataclass
class DatasetBuildResult:
  path: Path
  failures: list[tuple[str, str]]
  """(clip file, reason) of every clip file that was skipped."""
  summary: dict[str, Any]


def build_dataset(
  clips_dir: str | Path,
  robot: str,
  out: str | Path,
  walk: str | Path | None = None,
  squat: str | Path | None = None,
  workers: int = 1,
  log: Callable[[str], None] = print,
) -> DatasetBuildResult:
  """M_u from every clip in `clips_dir`, M_l from the walk/squat manifests, and the report.

  Manifests are checked first (clip names, frame ranges), so a typo fails before the long M_u
  pass. A clip file that cannot be used is listed in the result and skipped. Everything is
  written into a temporary folder that replaces `out` only when all of it is done."""
  from cwi.datasets.lower import build_lower_library, plan_lower_library
  from cwi.datasets.report import write_report
  from cwi.datasets.upper import build_upper_library
  from cwi.robots import get_robot

  spec = get_robot(robot)
  clips = find_clips(clips_dir)
  if not clips:
    raise FileNotFoundError(f"{clips_dir}: no {CLIP_SUFFIX} clip files")
  manifests: tuple[tuple[Kind, str | Path | None], ...] = (("walk", walk), ("squat", squat))
  plans = {
    kind: plan_lower_library(manifest, clips, spec, kind)
    for kind, manifest in manifests
    if manifest is not None
  }
  with atomic_folder(out) as tmp:
    upper = build_upper_library(clips, spec, tmp / "upper", workers=workers, log=log)
    lower = {
      kind: build_lower_library(plan, spec, tmp / "lower" / kind, log=log)
      for kind, plan in plans.items()
    }
    summary = {
      "format": "cwi.dataset",
      "robot": spec.name,
      "clips_dir": str(Path(clips_dir).resolve()),
      "clip_files": len(clips),
      "libraries": {
        "upper": "upper",
        **{kind: f"lower/{kind}" for kind in lower},
      },
      "manifests": {
        kind: str(Path(m).resolve()) for kind, m in (("walk", walk), ("squat", squat)) if m
      },
      "failures": [{"file": f, "reason": r} for f, r in upper.failures],
    }
    write_json(tmp / DATASET_FILE, summary)
    write_report(tmp, label=str(Path(out).resolve()), log=log)
  return DatasetBuildResult(Path(out), list(upper.failures), summary)
