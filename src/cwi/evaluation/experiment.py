"""`cwi experiment ablation|comparison`: train every method a study needs, evaluate each with the
same protocol, and write the study (`cwi compare`). On a GPU with a few thousand iterations this
is the paper's study; on the CPU with small `--iterations` it is a smoke run of the whole chain.

Each method trains its teacher (if it has one) and its student; the student is what is evaluated
(the paper compares deployable policies). The students take the paper's interface of each study
(Sec. IV): the comparison variant (hand keypoints plus the 17 upper joint references, the
joint-driven baselines' interface) in the comparison, the deployment variant (hand keypoints only)
in the ablations. A method that fails is reported and the others
go on; the study lists what failed.

Budget: every method of a study trains the same number of environment steps. `--iterations` is
each method's total; a two-stage method gives floor(iterations x teacher_share) (at least 1) to
its teacher and the rest to its student, a single-stage method all of them to its one stage.
Every stage runs `num_envs` envs for `num_steps_per_env` steps per iteration with the same PPO
epochs and mini-batches, so equal iterations are equal env-steps (iterations x num_envs x
num_steps_per_env) and equal learner updates. The plan is printed before any training starts and
saved in `experiment.json`, `study/plan.md` and the study's report.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal, TypedDict

import tyro

from cwi.files import write_file_atomic, write_json

if TYPE_CHECKING:
  from cwi.learning.options import StudentVariant

ABLATION_METHODS = ("cwi", "no-mc", "no-distill", "single-amp", "no-amp", "no-amass-up")
COMPARISON_METHODS = ("cwi", "hover", "falcon", "homie")
STUDENT_INTERFACE: dict[str, StudentVariant] = {"ablation": "deploy", "comparison": "joint"}
"""The student variant (`cwi train student --variant`) each study evaluates."""


@dataclass
class ExperimentOptions:
  study: tyro.conf.Positional[Literal["ablation", "comparison"]] = "ablation"
  """`cwi experiment ablation` (Tab. II) or `cwi experiment comparison` (Fig. 4)."""
  out: str = "cwi_experiment"
  robot: str = "oli"
  iterations: int = 2000
  """Training iterations of each method in total (a two-stage method splits them, see
  `teacher_share`): every method gets the same env-steps."""
  teacher_share: float = 0.5
  """A two-stage method's share of `iterations` for its teacher (rounded down, at least 1); the
  student gets the rest."""
  num_envs: int = 4096
  num_steps_per_env: int = 24
  """Env steps per env and iteration (every stage of every method)."""
  device: str = "cpu"
  dataset: str = ""
  seed: int = 0
  eval_episodes: int = 64
  eval_episode_s: float = 10.0
  methods: tuple[str, ...] = field(default_factory=tuple)
  """A subset of the study's methods; default: all of them."""


BUDGET_RULE = (
  "equal env-steps per method: --iterations is each method's total; a two-stage method's "
  "teacher gets floor(iterations x teacher_share) (at least 1) and its student the rest, a "
  "single-stage method trains all of them in its one stage; env-steps = iterations x num_envs x "
  "num_steps_per_env, the same for every stage"
)


@dataclass(frozen=True)
class StagePlan:
  stage: str
  iterations: int
  env_steps: int


@dataclass(frozen=True)
class MethodPlan:
  method: str
  stages: tuple[StagePlan, ...]

  @property
  def iterations(self) -> int:
    return sum(s.iterations for s in self.stages)

  @property
  def env_steps(self) -> int:
    return sum(s.env_steps for s in self.stages)

  def iterations_of(self, stage: str) -> int:
    return next(s.iterations for s in self.stages if s.stage == stage)


def split_iterations(total: int, teacher_share: float) -> tuple[int, int]:
  """(teacher, student) iterations of a two-stage method with `total` in all."""
  if not 0.0 < teacher_share < 1.0:
    raise ValueError(f"--teacher-share must be in (0, 1), got {teacher_share}")
  if total < 2:
    raise ValueError(
      f"--iterations is each method's total; a two-stage method needs at least 2 (one per "
      f"stage), got {total}"
    )
  teacher = min(max(math.floor(total * teacher_share), 1), total - 1)
  return teacher, total - teacher


def training_plan(
  names: tuple[str, ...],
  iterations: int,
  teacher_share: float,
  num_envs: int,
  num_steps_per_env: int,
) -> list[MethodPlan]:
  """Each method's stages with their iterations and env-steps (`BUDGET_RULE`)."""
  from cwi.variants import method

  if not 0.0 < teacher_share < 1.0:
    raise ValueError(f"--teacher-share must be in (0, 1), got {teacher_share}")
  if iterations < 1 or num_envs < 1 or num_steps_per_env < 1:
    raise ValueError(
      "--iterations, --num-envs and --num-steps-per-env must be at least 1, got "
      f"{iterations}, {num_envs}, {num_steps_per_env}"
    )
  per_iteration = num_envs * num_steps_per_env
  plans = []
  for name in names:
    try:
      two_stage = method(name).two_stage
    except NotImplementedError:
      continue  # Reported as failed when its turn comes.
    split = split_iterations(iterations, teacher_share) if two_stage else (0, iterations)
    stages = tuple(
      StagePlan(stage, n, n * per_iteration)
      for stage, n in zip(("teacher", "student"), split, strict=True)
      if n > 0
    )
    plans.append(MethodPlan(name, stages))
  return plans


def plan_record(plans: list[MethodPlan], options: ExperimentOptions) -> dict:
  """The plan as `experiment.json` keeps it."""
  return {
    "rule": BUDGET_RULE,
    "iterations": options.iterations,
    "teacher_share": options.teacher_share,
    "num_envs": options.num_envs,
    "num_steps_per_env": options.num_steps_per_env,
    "methods": [
      {
        "method": p.method,
        "stages": [asdict(s) for s in p.stages],
        "iterations": p.iterations,
        "env_steps": p.env_steps,
      }
      for p in plans
    ],
  }


def plan_markdown(plans: list[MethodPlan]) -> str:
  """The plan as a markdown table (printed, `study/plan.md`, the report's last section)."""
  rows = [
    "| method | stages (iterations) | iterations | env-steps |",
    "|---|---|---:|---:|",
    *(
      f"| {p.method} | {' + '.join(f'{s.stage} {s.iterations}' for s in p.stages)} | "
      f"{p.iterations} | {p.env_steps} |"
      for p in plans
    ),
  ]
  return "\n".join(["## Training plan", "", f"Rule: {BUDGET_RULE}.", "", *rows, ""])


class _CommonTrainOptions(TypedDict):
  """The `TrainOptions` fields every run of a study shares, typed per field so that
  `TrainOptions(**common)` is checked as the keywords it stands for."""

  robot: str
  dataset: str
  num_envs: int
  num_steps_per_env: int
  device: str
  seed: int
  log_root: str
  replay_file: bool


class _StageBudget(TypedDict):
  max_iterations: int
  save_interval: int


def run_experiment(options: ExperimentOptions, log: Callable[[str], None] = print) -> dict:
  from cwi.evaluation import compare
  from cwi.evaluation.protocol import EvalProtocol
  from cwi.scripts import train
  from cwi.variants import method

  study = ABLATION_METHODS if options.study == "ablation" else COMPARISON_METHODS
  names = options.methods or study
  unknown = [n for n in names if n not in study]
  if unknown:
    raise ValueError(f"{unknown} are not methods of the {options.study} study {study}")
  out = Path(options.out).resolve()
  plans = training_plan(
    names, options.iterations, options.teacher_share, options.num_envs, options.num_steps_per_env
  )
  plan_md = plan_markdown(plans)
  log(f"[experiment] {options.study}: training plan (before any training)")
  log(plan_md)
  write_file_atomic(out / "study" / "plan.md", plan_md)
  common = _CommonTrainOptions(
    robot=options.robot,
    dataset=options.dataset,
    num_envs=options.num_envs,
    num_steps_per_env=options.num_steps_per_env,
    device=options.device,
    seed=options.seed,
    log_root=str(out / "runs"),
    # A study's runs are never resumed: no 0.5 GB replay file beside each checkpoint.
    replay_file=False,
  )

  def stage_budget(plan: MethodPlan, stage: str) -> _StageBudget:
    n = plan.iterations_of(stage)
    return {"max_iterations": n, "save_interval": n}

  protocol = EvalProtocol(
    episodes=options.eval_episodes,
    episode_s=options.eval_episode_s,
    seed=options.seed,
    dataset=options.dataset,
    device=options.device,
  )
  planned = {p.method: p for p in plans}
  results, failures = [], {}
  for name in names:
    log(f"[experiment] {options.study}: {name}")
    try:
      m = method(name)
      plan = planned[name]
      teacher = None
      if m.two_stage:
        teacher = train.run_training(
          train.TrainOptions(
            stage="teacher", method=name, **stage_budget(plan, "teacher"), **common
          ),
          log=log,
        )
      student = train.run_training(
        train.TrainOptions(
          stage="student",
          method=name,
          variant=STUDENT_INTERFACE[options.study],
          teacher=str(teacher.checkpoint) if teacher else None,
          **stage_budget(plan, "student"),
          **common,
        ),
        log=log,
      )
      # Evaluated with the study's protocol; a no-distill run is marked from its summary.
      results += compare.gather_results([student.checkpoint], [name], protocol, log=log)
    except (NotImplementedError, ValueError, FileNotFoundError, FloatingPointError) as err:
      failures[name] = f"{type(err).__name__}: {err}"
      log(f"[experiment] {name} failed: {failures[name]}")
  written = compare.write_comparison(results, out / "study") if results else {}
  if "report.md" in written:
    # The plan goes into the study's report too (after what `cwi compare` wrote).
    report = written["report.md"]
    write_file_atomic(report, report.read_text().rstrip("\n") + "\n\n" + plan_md)
  written["plan.md"] = out / "study" / "plan.md"
  summary = {
    "study": options.study,
    "methods": list(names),
    "plan": plan_record(plans, options),
    "evaluated": [r.name for r in results],
    "failed": failures,
    "written": [str(p) for p in written.values()],
  }
  write_json(out / "experiment.json", summary)
  log(f"[experiment] evaluated {len(results)} of {len(names)} methods; study in {out / 'study'}")
  for name, why in failures.items():
    log(f"  not run: {name}: {why}")
  return summary
