"""Statistics of a built dataset: the paper's Fig. 3 picture, counts and durations per library.

Fig. 3 of the paper shows why M_l is curated instead of taken from the corpus: (a) the corpus base
height piles up near standing, leaving the low end of the commanded height range empty, and (b) the
corpus (v_x, yaw rate) clusters at the origin, leaving the edges of the command box bare. We draw
the same two panels for the corpus of a build (every M_u clip, from its `base_state`) against the
robot's command box, with the M_l libraries overlaid, and count how much of the box is covered.

Written into the dataset folder: report.png, report.json, report.txt. Clips whose meta says
`format: synthetic` (cwi.motion.synthetic) are labelled as synthetic everywhere, so a picture of a
synthetic test corpus is not mistaken for a picture of mocap data.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cwi.datasets.clips import DATASET_FILE
from cwi.datasets.lower import KINDS, LowerBodyLibrary
from cwi.datasets.upper import PAPER_FRAMES, UpperBodyLibrary
from cwi.files import write_file_atomic, write_json

REPORT_PNG = "report.png"
REPORT_JSON = "report.json"
REPORT_TXT = "report.txt"
GRID = 12
"""The command box is split into GRID x GRID cells to measure how much of it the corpus covers."""
HEIGHT_BINS = 10
MAX_SCATTER_POINTS = 50_000


def _open_libraries(dataset_dir: Path) -> tuple[UpperBodyLibrary, dict[str, LowerBodyLibrary]]:
  info_path = dataset_dir / DATASET_FILE
  info = json.loads(info_path.read_text()) if info_path.is_file() else {}
  paths = info.get("libraries", {"upper": "upper", **{k: f"lower/{k}" for k in KINDS}})
  upper_dir = dataset_dir / paths.get("upper", "upper")
  if not (upper_dir / "manifest.json").is_file():
    raise FileNotFoundError(
      f"{dataset_dir}: no upper-body library at {upper_dir}; not a built dataset "
      "(make one with `cwi dataset build`)"
    )
  lower = {
    kind: LowerBodyLibrary(dataset_dir / paths[kind])
    for kind in KINDS
    if kind in paths and (dataset_dir / paths[kind] / "manifest.json").is_file()
  }
  return UpperBodyLibrary(upper_dir, split="all"), lower


def _duration_s(frames: np.ndarray, fps: np.ndarray) -> float:
  return float(np.sum(frames / fps)) if len(frames) else 0.0


def _fraction(mask: np.ndarray) -> float:
  return float(mask.mean()) if mask.size else 0.0


def _count(n: int, noun: str) -> str:
  return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _corpus_label(synthetic: int, clips: int) -> str:
  if synthetic == 0:
    return "corpus"
  if synthetic == clips:
    return "corpus (synthetic)"
  return f"corpus ({synthetic} of {clips} clips synthetic)"


def dataset_statistics(
  dataset_dir: str | Path, label: str | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
  """(statistics for report.json, per-frame arrays for the plot); `label` names the dataset in
  them (default: its resolved path)."""
  dataset_dir = Path(dataset_dir)
  upper, lower = _open_libraries(dataset_dir)
  manifest = upper.manifest
  ranges = manifest["command_ranges"]
  base = np.asarray(upper.feature("base_state"), dtype=np.float32)
  height, vx, yaw = base[:, 0], base[:, 1], base[:, 3]
  frames = np.diff(upper.clip_offsets)
  synthetic = [c["name"] for c in manifest["clips"] if c.get("synthetic")]
  split = manifest["split"]

  def part(name: str) -> dict[str, Any]:
    c0, c1 = split[name]["clips"]
    return {
      "clips": c1 - c0,
      "frames": int(split[name]["frames"][1] - split[name]["frames"][0]),
      "duration_s": _duration_s(frames[c0:c1], upper.fps[c0:c1]),
    }

  bpf = upper.bytes_per_frame
  duration = _duration_s(frames, upper.fps)
  libraries: dict[str, Any] = {
    "upper": {
      "clips": upper.num_clips,
      "frames": upper.num_frames,
      "duration_s": duration,
      "hours": duration / 3600.0,
      "synthetic_clips": len(synthetic),
      "synthetic_clip_names": synthetic,
      "train": part("train"),
      "eval": part("eval"),
      "bytes_per_frame": bpf,
      "size_bytes": upper.num_frames * bpf,
      "size_gb_at_7M_frames": PAPER_FRAMES * bpf / 1e9,
    }
  }
  arrays = {"height": height, "vx": vx, "yaw": yaw}
  for kind, lib in lower.items():
    clips = lib.manifest["clips"]
    lib_frames = np.diff(lib.clip_offsets)
    h = np.asarray(lib.feature("base_height"))[:, 0]
    libraries[kind] = {
      "clips": lib.num_clips,
      "frames": lib.num_frames,
      "duration_s": _duration_s(lib_frames, lib.fps),
      "synthetic_clips": sum(bool(c.get("synthetic")) for c in clips),
      "base_height_range_m": [float(h.min()), float(h.max())],
      "v_x_mean": float(np.asarray(lib.feature("base_lin_vel"))[:, 0].mean()),
      "clip_list": [
        {
          "name": c["name"],
          "duration_s": (c["frames"][1] - c["frames"][0]) / c["fps"],
          "synthetic": bool(c.get("synthetic")),
        }
        for c in clips
      ],
    }
    arrays[f"{kind}_height"] = h
    arrays[f"{kind}_vx"] = np.asarray(lib.feature("base_lin_vel"))[:, 0]
    arrays[f"{kind}_yaw"] = np.asarray(lib.feature("yaw_rate"))[:, 0]

  h_lo, h_hi = ranges["base_height"]
  (x_lo, x_hi), (w_lo, w_hi) = ranges["lin_vel_x"], ranges["ang_vel_z"]
  in_box = (vx >= x_lo) & (vx <= x_hi) & (yaw >= w_lo) & (yaw <= w_hi)
  cells = np.zeros((GRID, GRID), dtype=bool)
  if in_box.any():
    i = np.minimum(((vx[in_box] - x_lo) / (x_hi - x_lo) * GRID).astype(int), GRID - 1)
    j = np.minimum(((yaw[in_box] - w_lo) / (w_hi - w_lo) * GRID).astype(int), GRID - 1)
    cells[i, j] = True
  counts, edges = np.histogram(height, bins=HEIGHT_BINS, range=(h_lo, h_hi))
  quantiles = np.percentile(height, [0, 5, 50, 95, 100]) if height.size else np.zeros(5)
  info_path = dataset_dir / DATASET_FILE
  failures = json.loads(info_path.read_text()).get("failures", []) if info_path.is_file() else []
  stats = {
    "robot": manifest["robot"],
    "dataset": label or str(dataset_dir.resolve()),
    "command_ranges": ranges,
    "libraries": libraries,
    "corpus": {
      "frames": int(height.size),
      "synthetic": _corpus_label(len(synthetic), upper.num_clips),
      "base_height": {
        "min_p5_median_p95_max_m": [float(q) for q in quantiles],
        "fraction_in_command_range": _fraction((height >= h_lo) & (height <= h_hi)),
        "fraction_below_mid_range": _fraction(height < 0.5 * (h_lo + h_hi)),
        "fraction_per_bin_of_command_range": {
          f"{a:.3f}-{b:.3f}": float(c / max(1, height.size))
          for a, b, c in zip(edges[:-1], edges[1:], counts, strict=True)
        },
      },
      "velocity": {
        "fraction_in_command_box": _fraction(in_box),
        "command_box_cells_with_frames": int(cells.sum()),
        "command_box_cells": GRID * GRID,
      },
    },
    "failures": failures,
  }
  return stats, arrays


def format_report(stats: dict[str, Any]) -> str:
  libs, corpus, ranges = stats["libraries"], stats["corpus"], stats["command_ranges"]
  up = libs["upper"]
  synthetic = f" ({up['synthetic_clips']} synthetic)" if up["synthetic_clips"] else ""
  lines = [
    f"CWI dataset report: robot {stats['robot']} ({stats['dataset']})",
    f"M_u upper body: {up['clips']} clips{synthetic}, {up['frames']} frames, "
    f"{up['duration_s']:.1f} s ({up['hours']:.2f} h); train {up['train']['clips']} clips / "
    f"{up['train']['frames']} frames, eval {up['eval']['clips']} / {up['eval']['frames']}",
    f"  {up['bytes_per_frame']} bytes/frame, {up['size_bytes'] / 1e6:.2f} MB; "
    f"{PAPER_FRAMES / 1e6:.0f} M frames would take {up['size_gb_at_7M_frames']:.2f} GB",
  ]
  for kind in KINDS:
    if kind not in libs:
      lines.append(f"M_l {kind}: not built (no --{kind} manifest)")
      continue
    lib = libs[kind]
    lo, hi = lib["base_height_range_m"]
    lines.append(
      f"M_l {kind}: {_count(lib['clips'], 'clip')}, {lib['frames']} frames, "
      f"{lib['duration_s']:.1f} s; "
      f"base height {lo:.3f}-{hi:.3f} m, mean v_x {lib['v_x_mean']:+.2f} m/s"
    )
    for clip in lib["clip_list"]:
      tag = "  (synthetic)" if clip["synthetic"] else ""
      lines.append(f"  {clip['name']:<48} {clip['duration_s']:6.1f} s{tag}")
  h, v = corpus["base_height"], corpus["velocity"]
  q = h["min_p5_median_p95_max_m"]
  (h_lo, h_hi), (x_lo, x_hi), (w_lo, w_hi) = (
    ranges["base_height"],
    ranges["lin_vel_x"],
    ranges["ang_vel_z"],
  )
  lines += [
    f"Corpus vs the command box ({corpus['frames']} frames, {corpus['synthetic']}):",
    f"  base height: median {q[2]:.3f} m (5-95%: {q[1]:.3f}-{q[3]:.3f} m); "
    f"{100 * h['fraction_in_command_range']:.1f}% of frames in [{h_lo:.2f}, {h_hi:.2f}] m, "
    f"{100 * h['fraction_below_mid_range']:.1f}% below {0.5 * (h_lo + h_hi):.3f} m",
    f"  (v_x, yaw rate): {100 * v['fraction_in_command_box']:.1f}% of frames in the box "
    f"v_x [{x_lo:+.2f}, {x_hi:+.2f}] m/s x yaw rate [{w_lo:+.2f}, {w_hi:+.2f}] rad/s; "
    f"{v['command_box_cells_with_frames']} of {v['command_box_cells']} cells of the box have "
    "frames",
  ]
  if stats["failures"]:
    lines.append(f"Clip files skipped by the build: {len(stats['failures'])}")
    lines += [f"  {f['reason']}" for f in stats["failures"]]
  if up["synthetic_clips"]:
    lines.append(
      "Note: synthetic clips (cwi.motion.synthetic, meta format 'synthetic') are procedural test "
      "motions, not mocap; their distribution says nothing about AMASS."
    )
  return "\n".join(lines)


def plot_distribution(
  path: str | Path, stats: dict[str, Any], arrays: dict[str, np.ndarray]
) -> Path:
  """Fig. 3: (a) base-height density vs the height range, (b) (v_x, yaw rate) vs the box."""
  # The Agg canvas directly, not pyplot: no global backend is switched for the caller.
  from matplotlib.backends.backend_agg import FigureCanvasAgg
  from matplotlib.figure import Figure
  from matplotlib.patches import Rectangle

  ranges = stats["command_ranges"]
  label = stats["corpus"]["synthetic"]
  fig = Figure(figsize=(11.0, 4.4), layout="constrained")
  FigureCanvasAgg(fig)
  ax_h, ax_v = fig.subplots(1, 2)
  colors = {"walk": "tab:orange", "squat": "tab:green"}

  h_lo, h_hi = ranges["base_height"]
  height = arrays["height"]
  top = max(1.0, float(height.max()) + 0.05) if height.size else 1.0
  bins = np.linspace(0.0, top, 61)
  ax_h.axvspan(h_lo, h_hi, color="tab:blue", alpha=0.15, label="command range")
  ax_h.hist(height, bins=bins, density=True, color="0.35", alpha=0.8, label=label)
  for kind in KINDS:
    if f"{kind}_height" in arrays:
      ax_h.hist(
        arrays[f"{kind}_height"],
        bins=bins,
        density=True,
        histtype="step",
        linewidth=1.6,
        color=colors[kind],
        label=f"M_l {kind}",
      )
  ax_h.set(xlabel="base height (m)", ylabel="density", title="(a) base-height density")
  ax_h.legend(loc="upper left", fontsize=8)

  (x_lo, x_hi), (w_lo, w_hi) = ranges["lin_vel_x"], ranges["ang_vel_z"]
  vx, yaw = arrays["vx"], arrays["yaw"]
  step = max(1, len(vx) // MAX_SCATTER_POINTS)
  ax_v.scatter(vx[::step], yaw[::step], s=3, color="0.35", alpha=0.35, linewidths=0, label=label)
  for kind in KINDS:
    if f"{kind}_vx" in arrays:
      kx, kw = arrays[f"{kind}_vx"], arrays[f"{kind}_yaw"]
      ax_v.scatter(kx, kw, s=4, color=colors[kind], alpha=0.6, linewidths=0, label=f"M_l {kind}")
  ax_v.add_patch(
    Rectangle(
      (x_lo, w_lo),
      x_hi - x_lo,
      w_hi - w_lo,
      fill=False,
      edgecolor="tab:blue",
      linewidth=2,
      label="command box",
    )
  )
  if vx.size:
    lo_x, hi_x = np.percentile(vx, [0.5, 99.5])
    lo_w, hi_w = np.percentile(yaw, [0.5, 99.5])
  else:
    lo_x = hi_x = lo_w = hi_w = 0.0
  ax_v.set_xlim(min(x_lo, lo_x) - 0.2, max(x_hi, hi_x) + 0.2)
  ax_v.set_ylim(min(w_lo, lo_w) - 0.3, max(w_hi, hi_w) + 0.3)
  ax_v.set(xlabel="base v_x (m/s)", ylabel="yaw rate (rad/s)", title="(b) base velocity")
  ax_v.legend(loc="upper left", fontsize=8, markerscale=3)

  up = stats["libraries"]["upper"]
  fig.suptitle(
    f"{stats['robot']}: {label}, {up['clips']} clips, {up['duration_s'] / 60:.1f} min, vs the "
    "command box"
  )
  buffer = io.BytesIO()
  fig.savefig(buffer, format="png", dpi=110)
  return write_file_atomic(path, buffer.getvalue())


def write_report(
  dataset_dir: str | Path,
  out_dir: str | Path | None = None,
  label: str | None = None,
  log: Callable[[str], None] = print,
) -> dict[str, Any]:
  """Write report.png, report.json and report.txt (into the dataset folder by default), log the
  text and return the statistics."""
  out = Path(out_dir or dataset_dir)
  stats, arrays = dataset_statistics(dataset_dir, label)
  plot_distribution(out / REPORT_PNG, stats, arrays)
  write_json(out / REPORT_JSON, stats)
  text = format_report(stats)
  write_file_atomic(out / REPORT_TXT, text + "\n")
  log(text)
  return stats
