"""Learning curves of `cwi train` runs, from their tensorboard event files, as one PNG + a CSV.

A run folder holds rsl_rl's `events.out.tfevents.*` (several after a resume). The panels group the
scalar tags rsl_rl, mjlab and cwi log (`Train/*`, `Loss/reward_<group>` from the multi-critic
learner, `Episode_Reward/*`, `Episode_Metrics/*`, `Episode_Termination/*`, the discriminators'
`Loss/<name>/*`, learning rate, policy std and `Curriculum/*`); a panel whose tags are absent is
left out. The CSV holds every plotted point (run, tag, iteration, env_steps, value), so numbers can
be quoted.
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from cwi.files import write_file_atomic

XAxis = Literal["iteration", "env-steps"]
EVENT_GLOB = "events.out.tfevents.*"


@dataclass(frozen=True)
class Panel:
  title: str
  pattern: str
  """Regular expression a whole tag must match to be drawn in this panel."""
  ylabel: str = ""
  log_y: bool = False


PANELS: tuple[Panel, ...] = (
  Panel("Mean episode return", r"Train/mean_reward", "return"),
  Panel("Mean episode length", r"Train/mean_episode_length", "steps"),
  # MultiCriticPPO logs each value head's mean per-step reward as Loss/reward_<group>.
  Panel("Reward per group (per step)", r"Loss/reward_(loco|upper|style|sum)", "reward"),
  Panel(
    "Episode reward terms",
    r"Episode_Reward/(lin_vel_xy|ang_vel_z|base_height|upper_dof_pos|tri_keypoint_pos"
    r"|head_tracking)",
    "reward per s",
  ),
  Panel(
    "Upper-body (K_u) and hand errors",
    r"Episode_Metrics/(upper_pos_error_m|upper_rot_error_rad|hand_pos_error_m"
    r"|hand_rot_error_rad|head_error_rad)",
    "m / rad",
  ),
  Panel(
    "Velocity and height errors",
    r"Episode_Metrics/(lin_vel_error|yaw_rate_error|height_error_m)",
    "m/s, rad/s, m",
  ),
  # mjlab logs how many of the envs reset that iteration ended by each term.
  Panel("Terminations (envs per reset)", r"Episode_Termination/.+", "envs"),
  Panel(
    "Discriminator outputs",
    r"Loss/[^/]+/(d_expert|d_policy|style_reward)",
    "D(s, s') / style reward",
  ),
  Panel(
    "Discriminator losses",
    r"Loss/[^/]+/(expert_loss|policy_loss|grad_penalty|loss)",
    "loss",
  ),
  Panel("PPO losses", r"Loss/(surrogate|value|value_[a-z]+|bc_loss|bc)", "loss"),
  Panel("Policy entropy", r"Loss/entropy", "entropy"),
  Panel("Policy std, BC weight", r"Policy/mean_std|Loss/bc_lambda", ""),
  # mjlab logs each curriculum term's return (the amplitude ramp's, HOMIE*'s ratio).
  Panel("Curricula", r"Curriculum/.+", ""),
  # The adaptive schedule moves the rate by factors of 1.5: a log scale shows it.
  Panel("Learning rate, KL", r"Loss/learning_rate(_.+)?|Loss/.*kl.*", "", log_y=True),
)


@dataclass(frozen=True)
class Run:
  """One run's scalars: tag -> [(iteration, value)], in iteration order."""

  folder: Path
  label: str
  scalars: dict[str, list[tuple[int, float]]]
  steps_per_iteration: int | None
  """Env steps collected per iteration (num_envs * num_steps_per_env), when the run says."""


def _event_files(folder: Path) -> list[Path]:
  return sorted(folder.glob(EVENT_GLOB))


def read_scalars(folder: str | Path) -> dict[str, list[tuple[int, float]]]:
  """Every scalar tag in `folder`'s event files; for a step logged twice (a resumed run that
  repeated an iteration) the last value wins."""
  from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

  folder = Path(folder)
  if not folder.is_dir():
    raise FileNotFoundError(f"{folder}: no such run folder")
  if not _event_files(folder):
    raise ValueError(
      f"{folder}: no tensorboard event files ({EVENT_GLOB}); expected a `cwi train` run folder"
    )
  # size_guidance 0: keep every point (the default samples long runs down to 10,000).
  acc = EventAccumulator(str(folder), size_guidance={"scalars": 0})
  acc.Reload()
  scalars: dict[str, list[tuple[int, float]]] = {}
  for tag in acc.Tags()["scalars"]:
    by_step = {int(e.step): float(e.value) for e in acc.Scalars(tag)}
    scalars[tag] = sorted(by_step.items())
  return scalars


def steps_per_iteration(folder: Path) -> int | None:
  """num_envs * num_steps_per_env from the run's summary.json (written by `cwi train`)."""
  path = folder / "summary.json"
  if not path.is_file():
    return None
  try:
    options = json.loads(path.read_text()).get("options", {})
  except (json.JSONDecodeError, AttributeError) as err:
    raise ValueError(f"{path}: not a JSON object with 'options' ({err})") from err
  envs, steps = options.get("num_envs"), options.get("num_steps_per_env")
  if not (isinstance(envs, int) and isinstance(steps, int)):
    return None
  return envs * steps


def _labels(folders: Sequence[Path], labels: Sequence[str]) -> list[str]:
  if labels:
    if len(labels) != len(folders):
      raise ValueError(f"--labels: {len(labels)} labels for {len(folders)} run folders")
    return list(labels)
  names = [f.name for f in folders]
  # Timestamped folders of different tasks may share a name: then say the task folder too.
  if len(set(names)) < len(names):
    names = [f"{f.parent.name}/{f.name}" for f in folders]
  return names


def load_runs(folders: Sequence[str | Path], labels: Sequence[str] = ()) -> list[Run]:
  paths = [Path(f) for f in folders]
  if not paths:
    raise ValueError("no run folders given")
  return [
    Run(p, label, read_scalars(p), steps_per_iteration(p))
    for p, label in zip(paths, _labels(paths, labels), strict=True)
  ]


def panel_tags(panel: Panel, runs: Sequence[Run]) -> list[str]:
  """The tags of `panel` that some run logged, in first-seen order."""
  pattern = re.compile(panel.pattern)
  tags = [t for run in runs for t in run.scalars if pattern.fullmatch(t)]
  return list(dict.fromkeys(tags))


def present_panels(
  runs: Sequence[Run], panels: Sequence[Panel] = PANELS
) -> list[tuple[Panel, list[str]]]:
  """The panels some run has a tag of, each with its tags; the others are left out."""
  return [(p, tags) for p in panels if (tags := panel_tags(p, runs))]


def _x(run: Run, iteration: int, x_axis: XAxis) -> float:
  if x_axis == "iteration":
    return iteration
  if run.steps_per_iteration is None:
    raise ValueError(
      f"{run.folder / 'summary.json'}: needs options.num_envs and options.num_steps_per_env "
      "(integers) to plot against env steps; use --x iteration"
    )
  # Iteration i is logged after its rollout: i + 1 rollouts collected so far.
  return (iteration + 1) * run.steps_per_iteration


def curves_csv(runs: Sequence[Run], panels: Sequence[Panel] = PANELS) -> str:
  """run,tag,iteration,env_steps,value for every plotted point; values as Python writes floats
  (the event file's float32 exactly)."""
  buf = io.StringIO()
  writer = csv.writer(buf, lineterminator="\n")
  writer.writerow(["run", "tag", "iteration", "env_steps", "value"])
  plotted = list(dict.fromkeys(t for _, tags in present_panels(runs, panels) for t in tags))
  for run in runs:
    for tag in plotted:
      for iteration, value in run.scalars.get(tag, []):
        steps = "" if run.steps_per_iteration is None else (iteration + 1) * run.steps_per_iteration
        writer.writerow([run.label, tag, iteration, steps, repr(value)])
  return buf.getvalue()


def _short(tag: str) -> str:
  """The legend name of a tag: its last part (with the discriminator's name when there is one)."""
  parts = tag.split("/")
  return "/".join(parts[-2:]) if len(parts) > 2 else parts[-1]


def curves_png(
  runs: Sequence[Run], x_axis: XAxis = "iteration", panels: Sequence[Panel] = PANELS
) -> bytes:
  """One figure, a panel per group of tags present; colour per tag, line style per run."""
  from matplotlib.backends.backend_agg import FigureCanvasAgg
  from matplotlib.figure import Figure

  present = present_panels(runs, panels)
  if not present:
    names = ", ".join(str(r.folder) for r in runs)
    raise ValueError(f"{names}: none of the plotted tags (Train/*, Loss/*, Episode_*) is logged")
  cols = min(3, len(present))
  rows = -(-len(present) // cols)
  fig = Figure(figsize=(5.2 * cols, 3.6 * rows), layout="constrained")
  FigureCanvasAgg(fig)
  styles = ("-", "--", ":", "-.")
  xlabel = "iteration" if x_axis == "iteration" else "env steps"
  for index, (panel, tags) in enumerate(present):
    ax = fig.add_subplot(rows, cols, index + 1)
    for r, run in enumerate(runs):
      for t, tag in enumerate(tags):
        points = run.scalars.get(tag)
        if not points:
          continue
        xs = [_x(run, i, x_axis) for i, _ in points]
        label = _short(tag) if len(runs) == 1 else f"{_short(tag)} [{run.label}]"
        ax.plot(
          xs,
          [v for _, v in points],
          color=f"C{t % 10}",
          linestyle=styles[r % len(styles)],
          marker="." if len(points) < 30 else None,
          label=label,
        )
    ax.set_title(panel.title, fontsize=10)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(panel.ylabel, fontsize=8)
    if panel.log_y and all(v > 0 for run in runs for t in tags for _, v in run.scalars.get(t, [])):
      ax.set_yscale("log")
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="best")
  fig.suptitle(", ".join(r.label for r in runs), fontsize=10)
  buf = io.BytesIO()
  fig.savefig(buf, format="png", dpi=80)
  return buf.getvalue()


def plot_runs(
  folders: Sequence[str | Path],
  out: str | Path,
  x_axis: XAxis = "iteration",
  labels: Sequence[str] = (),
) -> tuple[Path, Path]:
  """Write `out` (a .png) and the plotted series next to it (same name, .csv); both atomically."""
  out = Path(out)
  if out.suffix.lower() != ".png":
    raise ValueError(f"--out {out}: expected a file name ending in .png")
  runs = load_runs(folders, labels)
  png = curves_png(runs, x_axis)
  table = curves_csv(runs)
  csv_path = out.with_suffix(".csv")
  write_file_atomic(out, png)
  write_file_atomic(csv_path, table)
  return out, csv_path
