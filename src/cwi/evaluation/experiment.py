"""`cwi experiment ablation|comparison`: train every method a study needs, evaluate each with the
same protocol, and write the study (`cwi compare`). On a GPU with a few thousand iterations this
is the paper's study; on the CPU with small `--iterations` it is a smoke run of the whole chain.

Each method trains its teacher (if it has one) and its student; the student is what is evaluated
(the paper compares deployable policies). The students take the paper's interface of each study
(Sec. IV): the comparison variant (hand keypoints plus the 17 upper joint references, the
joint-driven baselines' interface) in the comparison, the deployment variant (hand keypoints only)
in the ablations. A method that fails is reported and the others
go on; the study lists what failed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import tyro

from cwi.files import write_json

ABLATION_METHODS = ("cwi", "no-mc", "no-distill", "single-amp", "no-amp", "no-amass-up")
COMPARISON_METHODS = ("cwi", "hover", "falcon", "homie")
STUDENT_INTERFACE = {"ablation": "deploy", "comparison": "joint"}
"""The student variant (`cwi train student --variant`) each study evaluates."""


@dataclass
class ExperimentOptions:
  study: tyro.conf.Positional[Literal["ablation", "comparison"]] = "ablation"
  """`cwi experiment ablation` (Tab. II) or `cwi experiment comparison` (Fig. 4)."""
  out: str = "cwi_experiment"
  robot: str = "oli"
  iterations: int = 1000
  """Training iterations of each stage (teacher, student) of each method."""
  num_envs: int = 4096
  device: str = "cpu"
  dataset: str = ""
  seed: int = 0
  eval_episodes: int = 64
  eval_episode_s: float = 10.0
  methods: tuple[str, ...] = field(default_factory=tuple)
  """A subset of the study's methods; default: all of them."""


def run_experiment(options: ExperimentOptions, log: Callable[[str], None] = print) -> dict:
  from cwi.evaluation.compare import gather_results, write_comparison
  from cwi.evaluation.protocol import EvalProtocol
  from cwi.learning.train import TrainOptions, run_training
  from cwi.variants import method

  study = ABLATION_METHODS if options.study == "ablation" else COMPARISON_METHODS
  names = options.methods or study
  unknown = [n for n in names if n not in study]
  if unknown:
    raise ValueError(f"{unknown} are not methods of the {options.study} study {study}")
  out = Path(options.out).resolve()
  common = dict(
    robot=options.robot,
    dataset=options.dataset,
    num_envs=options.num_envs,
    device=options.device,
    seed=options.seed,
    max_iterations=options.iterations,
    save_interval=options.iterations,
    log_root=str(out / "runs"),
  )
  protocol = EvalProtocol(
    episodes=options.eval_episodes,
    episode_s=options.eval_episode_s,
    seed=options.seed,
    dataset=options.dataset,
    device=options.device,
  )
  results, failures = [], {}
  for name in names:
    log(f"[experiment] {options.study}: {name}")
    try:
      m = method(name)
      teacher = None
      if m.two_stage:
        teacher = run_training(TrainOptions(stage="teacher", method=name, **common), log=log)
      student = run_training(
        TrainOptions(
          stage="student",
          method=name,
          variant=STUDENT_INTERFACE[options.study],
          teacher=str(teacher.checkpoint) if teacher else None,
          **common,
        ),
        log=log,
      )
      # Evaluated with the study's protocol; a no-distill run is marked from its summary.
      results += gather_results([student.checkpoint], [name], protocol, log=log)
    except (NotImplementedError, ValueError, FileNotFoundError, FloatingPointError) as err:
      failures[name] = f"{type(err).__name__}: {err}"
      log(f"[experiment] {name} failed: {failures[name]}")
  written = write_comparison(results, out / "study") if results else {}
  summary = {
    "study": options.study,
    "methods": list(names),
    "evaluated": [r.name for r in results],
    "failed": failures,
    "written": [str(p) for p in written.values()],
  }
  write_json(out / "experiment.json", summary)
  log(f"[experiment] evaluated {len(results)} of {len(names)} methods; study in {out / 'study'}")
  for name, why in failures.items():
    log(f"  not run: {name}: {why}")
  return summary
