"""`cwi compare`: several methods' `cwi eval` results side by side (paper Sec. IV).

A radar chart like the comparison figure (each metric min-max normalised across the methods so
that outward is better, raw values annotated) and the ablation table in Table II's layout (best
per column in bold; a row marked not comparable, the paper's w/o Distill, is shown with a dagger
and left out of the ranking except for its end-effector columns), tied together in report.md
with each method's provenance.

Statistics: each `cwi eval` result carries 95 % bootstrap intervals (`metrics_ci95`). A column's
best mark is tested against them (`best_significance`): it is significant only when the best
row's interval overlaps no other ranked row's; the table and report mark it "n.s." otherwise, and
the radar chart draws each interval as a radial bar after the same min-max normalisation. Older
results without intervals load; their intervals show as n/a and the marks they take part in are
not tested.

A run folder or checkpoint that has not been evaluated yet is evaluated first (`cwi eval` with
one `EvalOptions` for all); results evaluated under different protocols are refused, so every
row of a study comes from the same episodes, horizon, seed and data.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from cwi import runs
from cwi.evaluation.protocol import (
  STATISTICS_KEYS,
  EvalOptions,
  EvalProtocol,
  format_interval,
)
from cwi.metric_catalogue import CATALOGUE

COMPARISON_METRICS = ("SR", "p_err_mm", "R_err_rad", "v_err", "omega_err", "h_err_mm")
"""The radar chart's axes: the comparison study's metrics (all upper key bodies)."""

TABLE_COLUMNS = (
  "SR",
  "v_err",
  "omega_err",
  "h_err_mm",
  "p_ee_mm",
  "R_ee_rad",
  "d_dtw",
  "q_ddot_p95",
)
"""Table II's columns in its order, with SR (not in the paper's table) first."""

RANKED_WHEN_NOT_COMPARABLE = frozenset({"p_ee_mm", "R_ee_rad"})
"""The only columns ranked for a not-comparable row: Table II greys out (does not rank) all of
w/o Distill's other cells, the locomotion ones and d_dtw / q_ddot_p95 too."""

DAGGER = "†"

INNER_RADIUS = 0.15
"""Where a normalised 0 (the worst value) is drawn, so that the worst methods' labels do not all
meet at the centre."""
RADAR_TOP = 1.08
"""The chart's outer radius (a normalised 1 is drawn at 1.0)."""
RADAR_BAR_NUDGE = 0.025
"""rad between the interval bars of neighbouring methods on one axis."""
NOT_SIGNIFICANT = "n.s."


@dataclass(frozen=True)
class MethodResult:
  """One method's `cwi eval` metrics JSON, under the name it is shown with."""

  name: str
  source: Path
  """The metrics JSON it was read from."""
  task: str
  metrics: dict[str, float | None]
  protocol: dict = field(default_factory=dict)
  checkpoint: dict = field(default_factory=dict)
  not_comparable_locomotion: bool = False
  """Its locomotion (and other non end-effector) metrics are shown but not ranked."""
  intervals: dict[str, list[float] | None] = field(default_factory=dict)
  """`metrics_ci95`: [lo, hi] per metric; empty for results written before intervals existed."""

  def interval(self, metric: str) -> tuple[float, float] | None:
    """The metric's 95 % interval (lo, hi), or None when it has none."""
    raw = self.intervals.get(metric)
    if raw is None:
      return None
    return float(raw[0]), float(raw[1])

  def value(self, metric: str) -> float | None:
    """The metric as a finite float, or None when missing or not a number."""
    raw = self.metrics.get(metric)
    if isinstance(raw, bool) or not isinstance(raw, int | float):
      return None
    return float(raw) if math.isfinite(raw) else None


def higher_is_better(metric: str) -> bool:
  """SR and alive_s; every other metric is an error (lower is better). From
  `cwi.metric_catalogue.CATALOGUE`."""
  info = CATALOGUE.get(metric)
  return info is not None and info.higher_is_better


def label(metric: str) -> str:
  """A column / axis label with the unit, e.g. `h_err (mm)` (`cwi.metric_catalogue.CATALOGUE`)."""
  info = CATALOGUE.get(metric)
  return f"{info.label} ({info.unit})" if info else metric


def _metrics_json(path: Path) -> Path:
  """The metrics JSON a path names: itself, or the one in a run folder."""
  if path.is_file():
    return path
  if not path.is_dir():
    raise FileNotFoundError(f"{path}: no such metrics JSON or run folder")
  last = runs.last_checkpoint(path)
  if last is not None and runs.metrics_file(last).is_file():
    return runs.metrics_file(last)
  found = sorted(path.glob("*eval*.json"), key=lambda p: (p.stat().st_mtime, p.name))
  if not found:
    raise FileNotFoundError(
      f"{path}: no metrics JSON in this folder (expected model_<it>.eval.json from `cwi eval` "
      "next to the last checkpoint, or any *eval*.json)"
    )
  return found[-1]


def load_result(path: str | Path, name: str | None = None) -> MethodResult:
  """Read a `cwi eval` metrics JSON, given as the file or as a run folder holding one.

  The method is called `name`, else after the checkpoint's run folder, else the JSON's folder,
  else its task.
  """
  source = _metrics_json(Path(path))
  try:
    data = json.loads(source.read_text())
  except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
    raise ValueError(f"{source}: not a readable metrics JSON ({err})") from err
  if not isinstance(data, dict) or not isinstance(data.get("metrics"), dict):
    raise ValueError(f"{source}: not a `cwi eval` metrics JSON (no 'metrics' object)")
  checkpoint, protocol = _object(data, "checkpoint"), _object(data, "protocol")
  task = str(data.get("task") or "unknown")
  intervals = _intervals(source, data.get("metrics_ci95"))
  if not name:
    ckpt_path = checkpoint.get("path")
    run_folder = Path(ckpt_path).parent.name if ckpt_path else source.resolve().parent.name
    name = run_folder or task
  return MethodResult(
    name, source, task, dict(data["metrics"]), protocol, checkpoint, intervals=intervals
  )


def _object(data: dict, key: str) -> dict:
  """`data[key]` where it is a JSON object, else {} (absent, or an older JSON's other value)."""
  value = data.get(key)
  return value if isinstance(value, dict) else {}


def _intervals(source: Path, raw: object) -> dict[str, list[float] | None]:
  """`metrics_ci95` checked: {metric: [lo, hi] with lo <= hi, or null}; absent = {}."""
  if raw is None:
    return {}
  if not isinstance(raw, dict):
    raise ValueError(f"{source}: 'metrics_ci95' must be an object {{metric: [lo, hi]}}")
  out: dict[str, list[float] | None] = {}
  for metric, value in raw.items():
    if value is None:
      out[metric] = None
      continue
    ok = isinstance(value, list) and len(value) == 2
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if not ok or not all(math.isfinite(v) for v in value) or value[0] > value[1]:
      raise ValueError(
        f"{source}: 'metrics_ci95'.{metric} must be [lo, hi] finite numbers with lo <= hi or "
        f"null, got {value!r}"
      )
    out[metric] = [float(value[0]), float(value[1])]
  return out


def normalise(values: Sequence[float | None], higher_is_better: bool) -> list[float | None]:
  """Min-max normalise so that the best value maps to 1 and the worst to 0; all equal values
  map to 0.5; None / NaN stay None and take no part."""
  scale = _scale(values, higher_is_better)
  out: list[float | None] = []
  for v in values:
    if v is None or not math.isfinite(v):
      out.append(None)
    else:
      out.append(0.5 if scale is None else scale(v))
  return out


def _scale(
  values: Sequence[float | None], higher_is_better: bool
) -> Callable[[float], float] | None:
  """The min-max map of `normalise` (best 1, worst 0), or None when it is not defined (no
  finite value, or all equal)."""
  finite = [v for v in values if v is not None and math.isfinite(v)]
  if not finite or min(finite) == max(finite):
    return None
  lo, hi = min(finite), max(finite)
  if higher_is_better:
    return lambda v: (v - lo) / (hi - lo)
  return lambda v: (hi - v) / (hi - lo)


def normalise_intervals(
  results: Sequence[MethodResult], metric: str
) -> list[tuple[float, float] | None]:
  """Each result's interval of `metric` under the same min-max map as its value (`normalise`),
  as (worse end, better end); None where the result has no interval or no value, or the map is
  not defined (all values equal). The ends may fall outside [0, 1]."""
  scale = _scale([r.value(metric) for r in results], higher_is_better(metric))
  out: list[tuple[float, float] | None] = []
  for result in results:
    interval = result.interval(metric)
    if scale is None or interval is None or result.value(metric) is None:
      out.append(None)
      continue
    a, b = scale(interval[0]), scale(interval[1])
    out.append((min(a, b), max(a, b)))
  return out


def _format(value: float | None) -> str:
  return "n/a" if value is None else f"{value:.4g}"


def radar_chart(
  results: Sequence[MethodResult],
  metrics: Sequence[str],
  out_png: str | Path,
  out_svg: str | Path,
) -> list[str]:
  """Draw one polygon per method over `metrics` (outward = better); returns the notes on the
  skipped values (also printed under the chart)."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import numpy as np

  if len(metrics) < 3:
    raise ValueError(f"a radar chart needs at least 3 metrics, got {list(metrics)}")
  angles = np.linspace(0.0, 2.0 * np.pi, len(metrics), endpoint=False)
  columns = {m: normalise([r.value(m) for r in results], higher_is_better(m)) for m in metrics}
  bands = {m: normalise_intervals(results, m) for m in metrics}
  notes = [
    f"{r.name}: {m} n/a (skipped)"
    for m in metrics
    for r, v in zip(results, columns[m], strict=True)
    if v is None
  ]
  notes += [
    f"{r.name}: no 95 % intervals in its metrics JSON (CI n/a)" for r in results if not r.intervals
  ]
  fig, ax = plt.subplots(figsize=(8, 8), subplot_kw={"projection": "polar"})
  try:
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, result in enumerate(results):
      norm = np.array([np.nan if c[i] is None else c[i] for c in columns.values()])
      radius = INNER_RADIUS + (1.0 - INNER_RADIUS) * norm
      closed_a, closed_r = np.append(angles, angles[0]), np.append(radius, radius[0])
      color = colors[i % len(colors)]
      ax.plot(closed_a, closed_r, color=color, linewidth=2, label=result.name)
      keep = ~np.isnan(radius)
      if keep.all():
        ax.fill(angles, radius, color=color, alpha=0.12)
      # The 95 % interval as a radial bar, nudged sideways per method so that bars do not hide
      # each other; clipped to the plot.
      nudge = RADAR_BAR_NUDGE * (i - (len(results) - 1) / 2.0)
      for angle, metric in zip(angles, metrics, strict=True):
        band = bands[metric][i]
        if band is None:
          continue
        ends = np.clip(INNER_RADIUS + (1.0 - INNER_RADIUS) * np.array(band), 0.0, RADAR_TOP)
        ax.plot(
          [angle + nudge] * 2,
          ends,
          color=color,
          linewidth=1.2,
          marker="_",
          markersize=6,
          gid=f"ci95:{result.name}:{metric}",
        )
      for angle, r, metric in zip(angles, radius, metrics, strict=True):
        if not np.isnan(r):
          ax.annotate(
            _format(result.value(metric)),
            (angle, r),
            textcoords="offset points",
            xytext=(4, 4 + 9 * (i % 3)),
            fontsize=7,
            color=color,
          )
    arrows = ["↑" if higher_is_better(m) else "↓" for m in metrics]
    ax.set_xticks(angles)
    ax.set_xticklabels([f"{label(m)} {a}" for m, a in zip(metrics, arrows, strict=True)])
    ax.set_ylim(0.0, RADAR_TOP)
    ax.set_yticks([INNER_RADIUS + (1.0 - INNER_RADIUS) * t for t in (0.0, 0.5, 1.0)])
    ax.set_yticklabels([])
    ax.set_title(
      "min-max normalised across methods; outward = better; bars: 95 % intervals", pad=24
    )
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=min(len(results), 4))
    if notes:
      fig.text(0.02, 0.02, "\n".join(notes), fontsize=7, va="bottom")
    fig.tight_layout()
    fig.savefig(out_png, dpi=150)
    fig.savefig(out_svg)
  finally:
    plt.close(fig)
  return notes


def _ranked(result: MethodResult, metric: str) -> bool:
  return not result.not_comparable_locomotion or metric in RANKED_WHEN_NOT_COMPARABLE


def best_rows(results: Sequence[MethodResult], metric: str) -> set[int]:
  """Indices of the rows holding the best ranked value of `metric` (ties: all of them)."""
  values = {i: r.value(metric) for i, r in enumerate(results) if _ranked(r, metric)}
  finite = {i: v for i, v in values.items() if v is not None}
  if not finite:
    return set()
  best = (max if higher_is_better(metric) else min)(finite.values())
  return {i for i, v in finite.items() if v == best}


def best_significance(results: Sequence[MethodResult], metric: str) -> str | None:
  """Whether the column's best mark (`best_rows`) is statistically significant.

  Rule (non-overlapping 95 % intervals): "significant" when exactly one ranked row holds the
  best value and its interval is disjoint from the interval of every other ranked row with a
  value (the runner-up included; for SR, higher is better: best lo > other hi; for the errors:
  best hi < other lo; intervals are closed, so touching ends overlap). "not significant" when
  the best value is tied, or an interval overlaps. None (not tested) when there is no other
  ranked row with a value, or the best row or one of them has no interval (an older result).
  Non-overlap of two 95 % intervals is a conservative test of a difference (it implies p < 0.05,
  not the reverse): "n.s." means "not shown to differ", not "equal".
  """
  best = best_rows(results, metric)
  if not best:
    return None
  others = [
    r
    for i, r in enumerate(results)
    if i not in best and _ranked(r, metric) and r.value(metric) is not None
  ]
  if len(best) > 1:
    return "not significant"
  if not others:
    return None
  top = results[next(iter(best))].interval(metric)
  rest = [r.interval(metric) for r in others]
  if top is None or any(ci is None for ci in rest):
    return None
  if higher_is_better(metric):
    disjoint = all(top[0] > ci[1] for ci in rest if ci is not None)
  else:
    disjoint = all(top[1] < ci[0] for ci in rest if ci is not None)
  return "significant" if disjoint else "not significant"


def ablation_table(
  results: Sequence[MethodResult], columns: Sequence[str] = TABLE_COLUMNS
) -> tuple[str, str]:
  """Table II: (Markdown, CSV). Rows in the given order; each cell the value and its 95 %
  interval ([lo, hi], n/a when the result has none); best per column bold (Markdown) or starred
  (CSV), with "(n.s.)" when `best_significance` finds it not significant; a not-comparable row's
  unranked cells carry a dagger. The CSV has the interval in two columns after each value."""
  best = {m: best_rows(results, m) for m in columns}
  verdict = {m: best_significance(results, m) for m in columns}
  header = ["Method", *(label(m) for m in columns)]
  csv_header = ["Method"]
  for m in columns:
    csv_header += [label(m), f"{label(m)} ci95 lo", f"{label(m)} ci95 hi"]
  md_rows, csv_rows = [], []
  for i, result in enumerate(results):
    name = result.name + (DAGGER if result.not_comparable_locomotion else "")
    md, flat = [f"**{name}**"], [name]
    for metric in columns:
      text = _format(result.value(metric))
      ci = result.interval(metric)
      ci_text = format_interval(list(ci)) if ci else "n/a"
      ns = f" ({NOT_SIGNIFICANT})" if verdict[metric] == "not significant" else ""
      if not _ranked(result, metric):
        md.append(f"*{text}*{DAGGER} {ci_text}")
        flat.append(text + DAGGER)
      elif i in best[metric]:
        md.append(f"**{text}**{ns} {ci_text}")
        flat.append(text + "*" + ns)
      else:
        md.append(f"{text} {ci_text}")
        flat.append(text)
      flat += [_format(ci[0]), _format(ci[1])] if ci else ["n/a", "n/a"]
    md_rows.append(md)
    csv_rows.append(flat)
  lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
  lines += ["| " + " | ".join(row) + " |" for row in md_rows]
  directions = ", ".join(label(m) for m in columns if higher_is_better(m)) or "none"
  lines += [
    "",
    f"**Bold**: best per column (higher is better for {directions}; lower otherwise). "
    "[lo, hi]: 95 % bootstrap interval over episodes (n/a: none in the metrics JSON). "
    f"({NOT_SIGNIFICANT}): the best value's interval overlaps another ranked row's, or the best "
    "is tied: not shown to differ.",
  ]
  untested = [label(m) for m in columns if verdict[m] is None and best[m]]
  if untested:
    lines.append(f"Best marks not tested (an interval is missing): {', '.join(untested)}.")
  for result in results:
    if result.not_comparable_locomotion:
      lines.append(
        f"{DAGGER} *{result.name}* fails upper-body tracking: its locomotion and other "
        "non end-effector metrics are reported for transparency but not directly comparable, "
        "so not ranked."
      )
  buffer = io.StringIO()
  writer = csv.writer(buffer, lineterminator="\n")
  writer.writerow(csv_header)
  writer.writerows(csv_rows)
  return "\n".join(lines) + "\n", buffer.getvalue()


def git_commit(cwd: str | Path | None = None) -> str:
  """`git rev-parse HEAD` of the repository holding this code, or "unknown"."""
  try:
    done = subprocess.run(
      ["git", "rev-parse", "HEAD"],
      cwd=cwd or Path(__file__).resolve().parent,
      capture_output=True,
      text=True,
      timeout=10,
    )
  except (OSError, subprocess.SubprocessError):
    return "unknown"
  commit = done.stdout.strip()
  return commit if done.returncode == 0 and commit else "unknown"


def report(results: Sequence[MethodResult], table_md: str, notes: Sequence[str]) -> str:
  """report.md: the table, the figure and each method's provenance."""
  lines = ["# Method comparison", "", "## Ablation table (Table II layout)", "", table_md]
  lines += statistics_section(results)
  lines += ["## Radar chart", "", "![comparison](comparison.png)", ""]
  lines += ["Vector version: [comparison.svg](comparison.svg).", ""]
  lines += [f"- {note}" for note in notes]
  lines += ["", "## Provenance", "", f"cwi code commit: `{git_commit()}`", ""]
  for result in results:
    ckpt = result.checkpoint
    lines += [
      f"### {result.name}",
      "",
      f"- metrics JSON: `{result.source}`",
      f"- task: {result.task}",
      f"- checkpoint: `{ckpt.get('path', 'unknown')}`",
      f"- sha256 (first 16): `{ckpt.get('sha256_16', 'unknown')}`",
      f"- iteration: {ckpt.get('iteration', 'unknown')}",
      f"- protocol: `{json.dumps(result.protocol, sort_keys=True)}`",
      "",
    ]
  return "\n".join(lines)


def statistics_section(
  results: Sequence[MethodResult], columns: Sequence[str] = TABLE_COLUMNS
) -> list[str]:
  """report.md's statistics: how the intervals were made and each column's best-mark verdict."""
  settings = {json.dumps(r.protocol.get("bootstrap"), sort_keys=True) for r in results}
  lines = ["## Statistics", ""]
  episodes = sorted({str(r.protocol.get("episodes", "?")) for r in results})
  lines.append(f"- episodes per method: {', '.join(episodes)}")
  lines += [f"- intervals: `{s}`" for s in sorted(settings) if s != "null"]
  lines += [
    f"- {r.name}: no intervals (older metrics JSON): CI n/a" for r in results if not r.intervals
  ]
  lines.append(
    "- best mark: significant when the best value's 95 % interval overlaps no other ranked "
    "row's (`best_significance`)"
  )
  for metric in columns:
    best = best_rows(results, metric)
    if not best:
      continue
    names = ", ".join(results[i].name for i in sorted(best))
    verdict = best_significance(results, metric) or "not tested (interval n/a)"
    lines.append(f"- {label(metric)}: best {names}: {verdict}")
  return [*lines, ""]


OUTPUT_FILES = ("comparison.png", "comparison.svg", "ablation.md", "ablation.csv", "report.md")


def write_comparison(
  results: Sequence[MethodResult],
  out_dir: str | Path,
  metrics: Sequence[str] = COMPARISON_METRICS,
) -> dict[str, Path]:
  """Write the chart, the table (md, csv) and report.md into `out_dir`. Everything is made in a
  temporary folder next to it first; each file is then renamed into place."""
  if not results:
    raise ValueError("nothing to compare: no results")
  names = [r.name for r in results]
  if len(set(names)) != len(names):
    raise ValueError(f"method names must differ, got {names} (pass --names)")
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  tmp = Path(tempfile.mkdtemp(dir=out, prefix=".compare."))
  try:
    notes = radar_chart(results, metrics, tmp / "comparison.png", tmp / "comparison.svg")
    table_md, table_csv = ablation_table(results)
    (tmp / "ablation.md").write_text(table_md)
    (tmp / "ablation.csv").write_text(table_csv)
    (tmp / "report.md").write_text(report(results, table_md, notes))
    written = {}
    for name in OUTPUT_FILES:
      os.replace(tmp / name, out / name)
      written[name] = out / name
  finally:
    shutil.rmtree(tmp, ignore_errors=True)
  return written


def last_checkpoint(run: Path) -> Path | None:
  """The run folder's last `model_<it>.pt`, or None."""
  return runs.last_checkpoint(run)


def gather_results(
  paths: Sequence[str | Path],
  names: Sequence[str | None] | None = None,
  evaluation: EvalProtocol | None = None,
  log: Callable[[str], None] = print,
) -> list[MethodResult]:
  """Each path's result: a metrics JSON, a run folder holding one, or (evaluated now with the
  protocol of `evaluation`, when given) a checkpoint or a run folder without one. Results of
  different protocols are refused; `cwi train --method no-distill` runs are marked not
  comparable from their own summary."""
  from cwi.evaluation.protocol import method_of_checkpoint, run_eval
  from cwi.variants import METHODS

  names = list(names) if names else [None] * len(paths)
  if len(names) != len(paths):
    raise ValueError(f"--names gives {len(names)} names for {len(paths)} paths")
  results = []
  for path, name in zip(map(Path, paths), names, strict=True):
    checkpoint = path if path.suffix == ".pt" else None
    if path.is_dir() and not _has_metrics(path):
      checkpoint = last_checkpoint(path)
    if checkpoint is not None and evaluation is not None:
      metrics_json = runs.metrics_file(checkpoint)
      log(f"[compare] evaluating {checkpoint}")
      options = EvalOptions(**asdict(evaluation), checkpoint=str(checkpoint), out=str(metrics_json))
      run_eval(options, log=log)
      path = metrics_json
    result = load_result(path, name)
    ckpt = Path(str(result.checkpoint.get("path", "")))
    method = METHODS.get(method_of_checkpoint(ckpt)) if ckpt.name else None
    if method is not None and not method.locomotion_comparable:
      result = replace(result, not_comparable_locomotion=True)
    results.append(result)
  check_same_protocol(results)
  return results


def _has_metrics(run: Path) -> bool:
  try:
    _metrics_json(run)
  except FileNotFoundError:
    return False
  return True


def check_same_protocol(results: Sequence[MethodResult]) -> None:
  """Refuse results evaluated under different protocols, naming what differs (how their
  intervals were computed, `STATISTICS_KEYS`, may differ)."""
  first = results[0].protocol if results else {}
  for result in results[1:]:
    other = result.protocol
    keys = sorted(
      k
      for k in set(first) | set(other)
      if k not in STATISTICS_KEYS and first.get(k) != other.get(k)
    )
    if keys:
      diff = ", ".join(f"{k}: {first.get(k)!r} vs {other.get(k)!r}" for k in keys)
      raise ValueError(
        f"{results[0].name} and {result.name} were evaluated under different protocols "
        f"({diff}); evaluate both with the same `cwi eval` options"
      )


def mark_not_comparable(results: Sequence[MethodResult], name: str | None) -> list[MethodResult]:
  """The results with the method called `name` marked not comparable (the paper's w/o Distill)."""
  if name is None:
    return list(results)
  if name not in {r.name for r in results}:
    raise ValueError(f"--no-distill {name!r} names no method; methods: {[r.name for r in results]}")
  return [
    replace(r, not_comparable_locomotion=r.not_comparable_locomotion or r.name == name)
    for r in results
  ]
