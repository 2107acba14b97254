"""What `cwi train` is asked to do: `TrainOptions`, the run's options (the CLI's flags), in a module
that imports neither torch nor mjlab, so the CLI builds its help without them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from cwi.learning.bc import BcSchedule

AmpMode = Literal["dual", "single", "none"]
TeacherDiscriminators = Literal["frozen", "fine-tune"]
Stage = Literal["teacher", "student"]
StudentVariant = Literal["deploy", "joint"]
Distillation = Literal["rl+bc", "bc", "rl"]
UpperReference = Literal["m_u", "random_joints", "nominal"]
LrSchedule = Literal["adaptive", "fixed"]
StartState = Literal["data", "standing"]
STUDENT_TASK_VARIANT = {"deploy": "student", "joint": "student_joint"}

CPU_AMP_BATCH_SIZE = 1024
"""`TrainOptions.amp_batch_size` on the CPU: the AMP update's cost is linear in it (2 steps x 2
discriminators: 7.3 s at 4096, 1.3 s at 1024 per 256 x 24-step update on this project's CPU)."""


@dataclass
class TrainOptions:
  """`cwi train`'s options. An option counts as given when it differs from its default here: one
  left at its default takes the value of the `--resume` / `--teacher` run (robot, dataset,
  method, ...; `cwi.scripts.train.RUN_FIXES` / `TEACHER_FIXES`), one given with another value
  is an error naming both."""

  stage: Stage = "teacher"
  method: str = "cwi"
  """The method of the paper's studies (`cwi.variants.METHODS`): cwi; the ablations no-mc,
  no-distill, single-amp, no-amp, no-amass-up; the baselines hover, falcon, homie (falcon and
  homie are single-stage: `cwi train student`). Its switches override the options below."""
  robot: str = "oli"
  variant: StudentVariant = "deploy"
  """Student only: deploy (hand keypoints) or joint (plus the 17 upper joint references)."""
  dataset: str = ""
  num_envs: int = 4096
  """Left out with `--resume`: the run's (as `--num-steps-per-env`)."""
  max_iterations: int = 1000
  device: str = "cpu"
  """cpu, cuda or cuda:N; under torchrun, cuda is each process's cuda:<LOCAL_RANK>."""
  seed: int = 42
  log_root: str = "logs/cwi"
  run_name: str = ""
  save_interval: int = 50
  logger: Literal["tensorboard", "wandb"] = "tensorboard"
  resume: str | None = None
  """A checkpoint of an earlier run of the same task to continue from (its replay buffers too,
  from the `model_<it>.replay.pt` beside it when there is one)."""
  replay_file: bool = True
  """Write the discriminators' replay buffers beside each checkpoint (`model_<it>.replay.pt`, the
  folder's last one kept: up to 500 MiB at the default 2 x 200 k windows), so that `--resume`
  continues with them. `--no-replay-file` saves the disk (a study's runs that never resume); a
  resume then starts with empty buffers."""
  amp: AmpMode = "dual"
  single_critic: bool = False
  teacher: str | None = None
  """Student only: the teacher run's checkpoint."""
  distillation: Distillation = "rl+bc"
  bc: BcSchedule | None = None
  """Student only: lambda(it) of the BC term; None keeps the task's (1.0 -> 0.1 over 1000 its)."""
  init_critic_from_teacher: bool = True
  teacher_discriminators: TeacherDiscriminators = "frozen"
  """Student with a teacher: its discriminators start as the teacher's; frozen (the teacher's
  style reward, as the paper's L_RL) or fine-tune (trained on against the student's windows)."""
  num_steps_per_env: int = 24
  upper_reference: UpperReference = "m_u"
  """Training references of the upper body: M_u (CWI), random joint targets (w/o AMASS-up), or
  the nominal pose held still (a legs-first curriculum stage for small budgets, not the paper's:
  the arms do not swing the base while the legs learn; docs/cpu_recipe.md). Not taken from a
  `--resume` run: each stage gives its own (as --no-randomization)."""
  upper_amplitude: float | None = None
  """The arm-motion ramp (a curriculum stage for small budgets, not the paper's): M_u's upper
  references scaled about the nominal pose by an amplitude that starts here and moves toward 1
  while the episodes last and back while they fall (`cwi.env.amplitude_ramp`). Left out: no ramp
  (amplitude 1). A `--resume` of a ramp run needs it again and goes on from the checkpoint's
  amplitude, not this one; M_u only (--upper-reference m_u)."""
  start_state: StartState | None = None
  """How training episodes start: data (the paper's: legs and base from an M_l frame, arms from the
  M_u frame) or standing (mjlab's reset: the nominal standing pose at the env origin, and no
  upper_far termination, since the arms then start away from their reference). Left out: the
  `--resume` run's, else the `--teacher` run's (a student), else data. standing is a first
  curriculum stage for small budgets, and giving data to `--resume` a standing run is the next
  one (docs/cpu_recipe.md); `cwi eval` starts from the data either way."""
  walk_start_candidates: int | None = None
  """Data starts: a walk start is, of this many frames drawn from the walk library, the one whose
  base (v_x, v_y) is nearest the goal's (`DataResetCfg.walk_start_candidates`; for a library of
  walks in several directions, `cwi dataset propose --any-direction`). Left out: the `--resume`
  run's, else 1 (a uniform frame, as `cwi eval` draws)."""
  randomization: bool = True
  init_std: float | None = None
  """The actor's initial action std (action units). Left out: the `--resume` run's, else the
  task's (1.0, mjlab's). A new run's only: a resumed actor keeps its learnt std."""
  learning_rate: float | None = None
  """PPO's (initial) learning rate. Left out: the `--resume` run's, else the task's (1e-3)."""
  entropy_coef: float | None = None
  """PPO's entropy bonus. Left out: the `--resume` run's, else the task's (0.01, mjlab's). On the
  CPU recipe's teacher it raised the std from 0.30 to 0.34 in 185 iterations while the tracking
  errors stayed flat (docs/cpu_recipe.md section 6)."""
  amp_batch_size: int | None = None
  """Expert and policy windows per discriminator step. Left out: the `--resume` run's, else the
  task's (4096) on a GPU and `CPU_AMP_BATCH_SIZE` on the CPU, where the discriminator update at
  4096 took 63 % of the learner's time (benchmarks/learner.py, docs/cpu_recipe.md section 6)."""
  amp_grad_penalty: float | None = None
  """w_gp of the discriminators' loss (Eq. 4; the paper gives no value). Left out: the `--resume`
  run's, else the task's (10, AMP's). On the CPU recipe's teacher, 10 kept both discriminators at
  D = +-0.95 (style reward about 0.05); 100 brought them to +-0.75-0.8 (style reward 0.19-0.22),
  but in 270 iterations moved neither the stance nor the falls more than 10 did
  (docs/cpu_recipe.md section 10)."""
  lr_schedule: LrSchedule | None = None
  """adaptive (rsl_rl's KL rule, floor 1e-5) or fixed. Left out: the `--resume` run's, else the
  task's (adaptive). With a small init_std the adaptive rule sits at its floor (docs/cpu_recipe.md
  section 6)."""
  reference_bc: float | None = None
  """Teacher only: lambda of a BC term pulling the upper-body action means toward the actions whose
  joint targets are the reference's q_u^ref (`cwi.learning.reference_bc`): the CPU recipe's
  curriculum, not the paper's method; 0 turns it off. Left out: the `--resume` run's, else 0."""
