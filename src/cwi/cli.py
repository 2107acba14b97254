"""The `cwi` command line: one entry point, subcommands per stage of the pipeline."""

from __future__ import annotations

import json
import os
import sys
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np
import tyro

# torch warns about torch.jit.script when mjlab is imported; it says nothing about the user's run.
warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*", category=FutureWarning)

from cwi.demo import DemoOptions  # noqa: E402
from cwi.deploy.export import ExportOptions  # noqa: E402
from cwi.deploy.sim2sim import Sim2simOptions  # noqa: E402
from cwi.deploy.teleop import TeleopOptions  # noqa: E402
from cwi.evaluation.experiment import ExperimentOptions  # noqa: E402
from cwi.evaluation.protocol import EvalOptions, EvalProtocol  # noqa: E402
from cwi.learning.options import TrainOptions  # noqa: E402
from cwi.robots import get_robot, robot_description, robot_names  # noqa: E402
from cwi.scripts.play import PlayOptions  # noqa: E402

if TYPE_CHECKING:
  from cwi.robots.spec import RobotSpec


def _joint_table(spec: RobotSpec) -> str:
  header = (
    f"{'joint':<28} {'group':<5} {'lower':>7} {'upper':>7} {'effort':>6} {'vel':>5} "
    f"{'armature':>9} {'Kp':>7} {'Kd':>6} {'q0':>6} {'alpha':>6}"
  )
  rows = [header, "-" * len(header)]
  for j in spec.joints:
    rows.append(
      f"{j.name:<28} {j.group:<5} {j.lower:>7.3f} {j.upper:>7.3f} {j.effort_limit:>6.1f} "
      f"{j.velocity_limit:>5.1f} {j.armature:>9.5f} {j.stiffness:>7.1f} {j.damping:>6.2f} "
      f"{j.nominal:>6.3f} {j.action_scale:>6.3f}"
    )
  return "\n".join(rows)


def describe(spec: RobotSpec) -> str:
  """Human-readable summary of a robot spec (what `cwi robots show` prints)."""
  info = spec.to_dict()
  ranges = spec.command_ranges
  requested = spec.requested_command_ranges
  lines = [
    f"{spec.name}: {spec.description}",
    f"  actions {spec.num_actions} = lower {len(spec.lower_joints)} + upper "
    f"{len(spec.upper_joints)} + head {len(spec.head_joints)}; "
    f"physics {1 / spec.physics_dt:.0f} Hz, policy {1 / spec.policy_dt:.0f} Hz",
    f"  base body {spec.base_body}, IMU site {spec.imu_site}, feet {', '.join(spec.foot_bodies)}",
    f"  base height at q0 {spec.standing_base_height:.3f} m; feasible base height "
    f"[{spec.feasible_base_height[0]:.3f}, {spec.feasible_base_height[1]:.3f}] m",
    "",
    _joint_table(spec),
    "",
    "key bodies K_u: " + ", ".join(f"{r}={b}" for r, b in spec.upper_key_bodies.items()),
    "key bodies K_l: " + ", ".join(f"{r}={b}" for r, b in spec.lower_key_bodies.items()),
    f"head body: {spec.head_body}",
  ]
  for frame in info["hand_frames"]:
    lines.append(
      f"hand keypoint frame {frame['side']}: site {frame['site']} on {frame['body']}, "
      f"keypoints {frame['keypoint_offsets']}"
    )
  lines.append("command ranges (requested -> used):")
  for key in ("lin_vel_x", "lin_vel_y", "ang_vel_z", "base_height"):
    req, used = getattr(requested, key), getattr(ranges, key)
    mark = "" if req == used else "   (clipped to the feasible range)"
    lines.append(
      f"  {key:<12} [{req[0]:+.2f}, {req[1]:+.2f}] -> [{used[0]:+.3f}, {used[1]:+.3f}]{mark}"
    )
  for note in spec.notes:
    lines.append(f"note: {note}")
  return "\n".join(lines)


@dataclass
class RobotsList:
  """List the robots cwi knows."""

  def run(self) -> None:
    for name in robot_names():
      print(f"{name:<6} {robot_description(name)}")


@dataclass
class RobotsShow:
  """Show a robot's joint table, key bodies, hand keypoint frames and command ranges."""

  name: tyro.conf.Positional[str]
  json: bool = False
  """Print machine-readable JSON instead of the table."""

  def run(self) -> None:
    spec = get_robot(self.name)
    print(json.dumps(spec.to_dict(), indent=2) if self.json else describe(spec))


@dataclass
class RobotsStand:
  """Hold the nominal pose under PD in mjlab and report whether the robots stay up."""

  name: tyro.conf.Positional[str]
  num_envs: int = 16
  seconds: float = 5.0
  device: str = "cpu"

  def run(self) -> None:
    from cwi.robots.feasibility import passive_standing_margin
    from cwi.robots.standing import run_standing_check

    spec = get_robot(self.name)
    report = run_standing_check(spec, self.num_envs, self.seconds, self.device)
    result = report.as_dict() | {"passive_standing_margin": passive_standing_margin(spec)}
    print(json.dumps(result, indent=2))


RobotsCommand = (
  Annotated[RobotsList, tyro.conf.subcommand("list")]
  | Annotated[RobotsShow, tyro.conf.subcommand("show")]
  | Annotated[RobotsStand, tyro.conf.subcommand("stand")]
)


@dataclass
class Robots:
  """Robot models and their specs."""

  command: RobotsCommand

  def run(self) -> None:
    self.command.run()


@dataclass
class Retarget:
  """Retarget human motion files (BVH, AMASS npz) to a robot: one RobotClip npz per file.

  Folders are walked; valid outputs are skipped (rerun to resume); a bad file is reported and the
  batch goes on; the exit status is 1 if any file failed. A summary table is printed and saved as
  OUT/summary.json.
  """

  inputs: tyro.conf.Positional[tuple[str, ...]]
  out: str
  """Output folder."""
  robot: str = "oli"
  workers: int = 0
  """Processes; 0 = one per CPU core."""
  shard: str = "0/1"
  """I/N: take every N-th file starting at I (sorted order), to split a corpus across machines."""
  mapping: str | None = None
  """YAML skeleton mapping for BVH files that match no preset (see cwi.motion.presets)."""
  body_models: str | None = None
  """Folder with SMPL-H/SMPL-X model files for AMASS (approximate skeleton without it)."""
  fps: float = 50.0
  quiet: bool = False
  """No progress bar."""

  def run(self) -> int:
    from pathlib import Path

    from cwi.retarget.batch import find_jobs, format_summary, parse_shard, run_batch, write_summary

    get_robot(self.robot)  # Unknown robots fail before any work starts.
    index, count = parse_shard(self.shard)
    out = Path(self.out)
    jobs = find_jobs(self.inputs, out)[index::count]
    if not jobs:
      print("error: no .bvh or .npz files in the inputs", file=sys.stderr)
      return 2
    workers = self.workers or os.cpu_count() or 1
    results = list(
      run_batch(jobs, self.robot, workers, self.fps, self.mapping, self.body_models, not self.quiet)
    )
    print(format_summary(results))
    write_summary(out, results, {"robot": self.robot, "fps": self.fps})
    return 1 if any(r.status == "failed" for r in results) else 0


@dataclass
class DatasetBuild:
  """Build M_u from every clip in CLIPS_DIR, M_l from the walk/squat manifests, and the report.

  OUT gets upper/, lower/walk/, lower/squat/, dataset.json and report.png|json|txt; it is written
  in a temporary folder and replaces OUT only when complete. A clip file that cannot be used is
  reported and skipped; the exit status is 1 if any was. Manifest errors stop the build first.
  """

  clips_dir: tyro.conf.Positional[str]
  out: str
  """Output dataset folder."""
  robot: str = "oli"
  walk: str | None = None
  """YAML manifest of the walking clips (M_l walk)."""
  squat: str | None = None
  """YAML manifest of the squatting clips (M_l squat)."""
  workers: int = 1
  """Processes for the M_u pass; 0 = one per CPU core."""

  def run(self) -> int:
    from cwi.datasets import build_dataset

    result = build_dataset(
      self.clips_dir, self.robot, self.out, self.walk, self.squat, workers=self.workers
    )
    for _, reason in result.failures:
      print(f"failed: {reason}", file=sys.stderr)
    print(f"dataset written to {result.path}")
    return 1 if result.failures else 0


@dataclass
class DatasetPropose:
  """Rank clips' windows (the best of each) for a walking or squatting library; write a manifest
  proposal."""

  clips_dir: tyro.conf.Positional[str]
  kind: str
  """'walk' or 'squat'."""
  out: str
  """Where to write the proposed YAML manifest."""
  robot: str = "oli"
  top: int = 10
  """How many candidates the proposal lists."""
  window_s: float = 4.0
  """Window length (s); shorter clips are taken whole."""
  per_clip: int = 1
  """Windows per clip at most: the best, then others that meet the criteria and do not overlap."""
  any_direction: bool = False
  """Walks: steady walking in any planar direction (backward, sideways), not only forward."""

  def run(self) -> int:
    from cwi.datasets.lower import KINDS, propose_candidates

    if self.kind not in KINDS:  # As propose_candidates says it; narrows the str to a Kind.
      raise ValueError(f"kind must be one of {list(KINDS)}, got {self.kind!r}")
    proposal = propose_candidates(
      self.clips_dir,
      self.kind,
      self.robot,
      self.out,
      self.window_s,
      top=self.top,
      per_clip=self.per_clip,
      direction="any" if self.any_direction else "forward",
    )
    for candidate in proposal.candidates[: self.top]:
      print(f"{candidate.name} [{candidate.start_s:g}, {candidate.end_s:g}] s: {candidate.note()}")
    for _, reason in proposal.failures:
      print(f"failed: {reason}", file=sys.stderr)
    print(f"proposal written to {self.out}")
    return 1 if proposal.failures else 0


@dataclass
class DatasetReport:
  """Rewrite and print a built dataset's report (report.png|json|txt in DIR)."""

  dir: tyro.conf.Positional[str]

  def run(self) -> int:
    from cwi.datasets.report import write_report

    write_report(self.dir)
    return 0


DatasetCommand = (
  Annotated[DatasetBuild, tyro.conf.subcommand("build")]
  | Annotated[DatasetPropose, tyro.conf.subcommand("propose")]
  | Annotated[DatasetReport, tyro.conf.subcommand("report")]
)


@dataclass
class Dataset:
  """Decoupled motion libraries: M_u (upper body, all clips) and M_l (walk/squat AMP clips)."""

  command: DatasetCommand

  def run(self) -> int:
    return self.command.run()


@dataclass
class MotionSynth:
  """Write a synthetic human-motion corpus (walks, squats, gestures; labelled synthetic) as
  HumanMotion npz files that `cwi retarget` reads: the default data on a machine without mocap."""

  out: tyro.conf.Positional[str]
  seed: int = 0
  walks: int = 4
  squats: int = 2
  upper: int = 3
  """Upper-body gesture clips."""

  def run(self) -> int:
    from pathlib import Path

    from cwi.motion.synthetic import synthetic_corpus

    clips = synthetic_corpus(self.seed, self.upper, self.walks, self.squats)
    for motion in clips:
      path = motion.save(Path(self.out) / f"{motion.name}.npz")
      print(f"{path}  {motion.num_frames} frames, {motion.duration:.1f} s (synthetic)")
    return 0


@dataclass
class MotionShow:
  """Import a motion file (BVH, AMASS or HumanMotion npz) and print what was understood."""

  path: tyro.conf.Positional[str]
  mapping: str | None = None
  """YAML skeleton mapping for BVH files that match no preset."""
  body_models: str | None = None

  def run(self) -> int:
    from cwi.motion.human import MotionFormatError
    from cwi.motion.load import load_human_motion
    from cwi.motion.presets import load_mapping

    try:
      mapping = load_mapping(self.mapping) if self.mapping else None
      motion = load_human_motion(self.path, mapping, self.body_models)
    except MotionFormatError as err:
      print(f"error: {err}", file=sys.stderr)
      return 1
    print(
      f"{motion.name}: {motion.num_frames} frames at {motion.fps:g} fps, {motion.duration:.2f} s"
    )
    for key, value in motion.source.items():
      print(f"  {key}: {value}")
    pelvis = motion.position("pelvis")
    print(f"  joints ({len(motion.joint_names)}): {', '.join(motion.joint_names)}")
    print(
      f"  pelvis height {pelvis[:, 2].min():.2f}-{pelvis[:, 2].max():.2f} m, "
      f"travel {float(np.linalg.norm(pelvis[-1, :2] - pelvis[0, :2])):.2f} m"
    )
    return 0


MotionCommand = (
  Annotated[MotionSynth, tyro.conf.subcommand("synth")]
  | Annotated[MotionShow, tyro.conf.subcommand("show")]
)


@dataclass
class Motion:
  """Human motion: inspect an import, generate synthetic clips."""

  command: MotionCommand

  def run(self) -> int:
    return self.command.run()


@dataclass
class Play:
  """Run a CWI task (Cwi-Teacher-Oli, Cwi-Student-Oli, ...) under a zero, random or checkpoint
  policy in mjlab's viewer (viser in the browser, or native; command sliders, clip picker and
  reference markers), or headless with `--viewer none --steps K`: one summary line per second of
  sim time (mean reward, failures, K_u and hand errors).
  """

  task: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="TASK")]
  options: Annotated[PlayOptions, tyro.conf.OmitArgPrefixes]

  def run(self) -> int:
    from cwi.scripts.play import run_play

    return run_play(self.task, self.options)


EXIT_FAILED, EXIT_NAN, EXIT_INTERRUPTED = 1, 3, 130
"""`cwi train`'s exit statuses besides 0 and 2 (bad input, as every command)."""


def _train(stage: str, options: object) -> int:
  from cwi.learning.runner import CheckpointWriteError
  from cwi.scripts.train import TrainingInterrupted, describe, run_training

  options.stage = stage  # type: ignore[attr-defined]
  try:
    result = run_training(options)  # type: ignore[arg-type]
  except FloatingPointError as err:
    print(
      f"error: training stopped: {err}; checkpoints written before it are kept", file=sys.stderr
    )
    return EXIT_NAN
  except TrainingInterrupted as err:
    print(f"interrupted: {err}", file=sys.stderr)
    return EXIT_INTERRUPTED
  except CheckpointWriteError as err:
    print(f"error: {err}", file=sys.stderr)
    return EXIT_FAILED
  print(describe(result))
  return 0


@dataclass
class TrainTeacher:
  """Train the privileged teacher (multi-critic PPO with dual AMP) on Cwi-Teacher-<Robot>.
  Exit status: 0 done, 1 a checkpoint not written (disk full), 2 bad input, 3 stopped on a NaN,
  130 Ctrl-C (`cwi train --help` says more)."""

  options: Annotated[TrainOptions, tyro.conf.OmitArgPrefixes]

  def run(self) -> int:
    return _train("teacher", self.options)


@dataclass
class TrainStudent:
  """Distil a teacher into the deployable student (--variant deploy) or the joint-reference
  variant (--variant joint): multi-critic PPO on the teacher's rewards plus annealed BC toward the
  teacher's actions (--distillation rl+bc | bc | rl); needs --teacher CKPT unless rl. Robot,
  dataset, method and AMP mode left at their defaults come from the teacher's run. Exit status:
  0 done, 1 a checkpoint not written (disk full), 2 bad input, 3 stopped on a NaN, 130 Ctrl-C
  (`cwi train --help` says more)."""

  options: Annotated[TrainOptions, tyro.conf.OmitArgPrefixes]

  def run(self) -> int:
    return _train("student", self.options)


TrainCommand = (
  Annotated[TrainTeacher, tyro.conf.subcommand("teacher")]
  | Annotated[TrainStudent, tyro.conf.subcommand("student")]
)


@dataclass
class Train:
  """Train a CWI policy: logs, checkpoints, resume and a summary under --log-root.

  Exit status: 0 done; 1 a checkpoint could not be written (disk full; no temporary file is
  left); 2 bad input (an option; a missing, damaged or mismatched --resume / --teacher
  checkpoint: no run folder is made); 3 stopped on a NaN (the checkpoints before it are kept);
  130 interrupted by Ctrl-C (a last checkpoint is saved). An option left at its default takes the
  value of the --resume / --teacher run (robot, dataset, method, AMP mode); one given with
  another value is an error naming both.
  """

  command: TrainCommand

  def run(self) -> int:
    return self.command.run()


@dataclass
class Eval:
  """Score a checkpoint with the paper's metrics under one fixed protocol (held-out M_u clips,
  uniform goals, no randomisation, fixed seeds); writes a metrics JSON and prints a table."""

  options: Annotated[EvalOptions, tyro.conf.OmitArgPrefixes]

  def run(self) -> int:
    from cwi.evaluation.protocol import run_eval

    run_eval(self.options)
    return 0


@dataclass
class Compare:
  """Compare methods: metrics JSONs, or run folders / checkpoints (evaluated first with one
  protocol, `cwi eval`'s options below); writes a radar chart, the ablation table (Table II
  layout; Markdown and CSV) and report.md in --out. Mixed protocols are refused."""

  paths: tyro.conf.Positional[tuple[str, ...]]
  out: str
  """Output folder."""
  names: tuple[str, ...] = ()
  """One label per path, in order; default: each checkpoint's run folder name."""
  no_distill: str | None = None
  """The method whose locomotion metrics are not comparable (the paper's w/o Distill); runs of
  `--method no-distill` are marked from their summary."""
  protocol: Annotated[EvalProtocol, tyro.conf.OmitArgPrefixes] = field(default_factory=EvalProtocol)

  def run(self) -> int:
    from cwi.evaluation.compare import (
      ablation_table,
      gather_results,
      mark_not_comparable,
      write_comparison,
    )

    results = gather_results(self.paths, self.names, self.protocol)
    results = mark_not_comparable(results, self.no_distill)
    written = write_comparison(results, self.out)
    print(ablation_table(results)[0])
    for path in written.values():
      print(f"written: {path}")
    return 0


@dataclass
class Plot:
  """Plot `cwi train` runs' learning curves from their tensorboard logs (several runs overlaid):
  return and episode length, reward per group, tracking reward terms, K_u / hand errors,
  velocity / height errors, terminations, discriminator outputs and losses, learning rate.
  Panels whose tags a run did not log are left out. Writes FILE.png and the plotted series as
  FILE.csv."""

  runs: Annotated[tyro.conf.Positional[tuple[str, ...]], tyro.conf.arg(metavar="RUN_DIR")]
  out: str
  """Output PNG; the CSV goes next to it."""
  x: Literal["iteration", "env-steps"] = "iteration"
  """x axis: learning iteration, or env steps collected (num_envs * num_steps_per_env each)."""
  labels: tuple[str, ...] = ()
  """One legend label per run, in order; default: each run folder's name."""

  def run(self) -> int:
    from cwi.evaluation.curves import plot_runs

    png, table = plot_runs(self.runs, self.out, self.x, self.labels)
    print(f"written: {png}\nwritten: {table}")
    return 0


@dataclass
class Export:
  """Export a checkpoint's policy as ONNX (observation normaliser inside) with a metadata JSON
  (observation layout, joints with PD gains / q0 / action scale, control period, command ranges,
  provenance); checked against torch with onnxruntime."""

  options: Annotated[ExportOptions, tyro.conf.OmitArgPrefixes]

  def run(self) -> int:
    from cwi.deploy.export import export_policy

    export_policy(self.options)
    return 0


@dataclass
class Sim2sim:
  """Run an exported policy in plain MuJoCo on the CPU (no mjlab or Warp in the loop): headless,
  in a window or to video, commands from a script file, the keyboard or the teleop server;
  writes a JSON log. Exits 1 when the robot fell (unless --continue-after-fall) or the
  simulation diverged (a non-finite state or action)."""

  options: Annotated[Sim2simOptions, tyro.conf.OmitArgPrefixes]

  def run(self) -> int:
    from cwi.deploy.sim2sim import SimulationDiverged, run_sim2sim

    try:
      summary = run_sim2sim(self.options)
    except SimulationDiverged as err:
      print(f"error: {err}", file=sys.stderr)
      return 1
    return 1 if summary["falls"] and not self.options.continue_after_fall else 0


@dataclass
class Teleop:
  """Serve the WebXR teleoperation page (Meta Quest: headset + two controllers) or read the
  keyboard, and print the commands a policy would get (calibration, dead-man, 200 ms hold).
  To drive a simulated robot: `cwi sim2sim --export DIR --commands teleop`."""

  options: Annotated[TeleopOptions, tyro.conf.OmitArgPrefixes]

  def run(self) -> int:
    from cwi.deploy.teleop import run_teleop

    run_teleop(self.options)
    return 0


@dataclass
class Experiment:
  """Train every method of a study (ablation: cwi, no-mc, no-distill, single-amp, no-amp,
  no-amass-up; comparison: cwi vs HOVER*, FALCON*, HOMIE*), evaluate each deployable student
  with `cwi eval`, and write the study with `cwi compare`. Methods not built yet are reported,
  not run."""

  options: Annotated[ExperimentOptions, tyro.conf.OmitArgPrefixes]

  def run(self) -> int:
    from cwi.evaluation.experiment import run_experiment

    summary = run_experiment(self.options)
    return 0 if summary["evaluated"] else 1


@dataclass
class Demo:
  """The whole pipeline with no data, in minutes on a CPU: synthetic dataset, a few teacher and
  student iterations, the student evaluated, a report (prints where everything was written)."""

  options: Annotated[DemoOptions, tyro.conf.OmitArgPrefixes]

  def run(self) -> int:
    from cwi.demo import run_demo

    run_demo(self.options)
    return 0


# Top-level subcommands.
COMMANDS: dict[str, type] = {
  "robots": Robots,
  "motion": Motion,
  "retarget": Retarget,
  "dataset": Dataset,
  "play": Play,
  "train": Train,
  "eval": Eval,
  "compare": Compare,
  "plot": Plot,
  "export": Export,
  "sim2sim": Sim2sim,
  "teleop": Teleop,
  "experiment": Experiment,
  "demo": Demo,
}


VERBOSE_FLAG = "--verbose"
"""Anywhere on the command line: show what is quiet by default (Warp's kernel-compile lines)."""


def quiet_by_default(argv: list[str]) -> list[str]:
  """`argv` without `--verbose`; without it, Warp (through mjlab) compiles its kernels quietly
  (mjlab reads MJLAB_WARP_QUIET when it is first imported, so this runs before any command)."""
  if VERBOSE_FLAG in argv:
    os.environ["MJLAB_WARP_QUIET"] = "0"
    return [a for a in argv if a != VERBOSE_FLAG]
  os.environ.setdefault("MJLAB_WARP_QUIET", "1")
  return argv


def main(argv: list[str] | None = None) -> int:
  argv = quiet_by_default(list(sys.argv[1:] if argv is None else argv))
  cmd = tyro.extras.subcommand_cli_from_dict(
    COMMANDS, args=argv, config=(tyro.conf.OmitSubcommandPrefixes,), prog="cwi"
  )
  try:
    code = cmd.run()
  except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED
  except KeyError as err:
    print(f"error: {err.args[0]}", file=sys.stderr)
    return 2
  except (ValueError, FileNotFoundError) as err:
    print(f"error: {err}", file=sys.stderr)
    return 2
  return int(code or 0)


if __name__ == "__main__":
  sys.exit(main())
