"""The methods of the paper's studies as data: each ablation changes only its switch, the
baselines not built yet say what they need."""

from __future__ import annotations

import pytest

from cwi.learning.options import TrainOptions
from cwi.variants import METHODS, method, stage_options


def test_ablations_change_one_switch_each() -> None:
  base = TrainOptions()
  changed = {
    name: {
      k
      for k, v in vars(stage_options(name, TrainOptions(stage="student", teacher="t.pt"))).items()
      if v != vars(TrainOptions(stage="student", teacher="t.pt"))[k]
    }
    for name in ("cwi", "no-mc", "no-distill", "single-amp", "no-amp", "no-amass-up")
  }
  assert changed == {
    "cwi": set(),
    "no-mc": {"single_critic"},
    "no-distill": {"distillation"},
    "single-amp": {"amp"},
    "no-amp": {"amp"},
    "no-amass-up": {"upper_reference"},
  }
  assert stage_options("no-amp", base).amp == "none"
  assert not METHODS["no-distill"].locomotion_comparable


def test_falcon_is_one_dual_agent_stage_without_amp() -> None:
  falcon = method("falcon")
  assert not falcon.two_stage
  options = stage_options("falcon", TrainOptions(stage="student"))
  assert (options.distillation, options.amp) == ("rl", "none")
  cfg = {"algorithm": {"class_name": "cwi.learning.mc_ppo:MultiCriticPPO"}}
  falcon.configure_agent(cfg, "student")
  assert cfg["algorithm"]["class_name"] == "cwi.learning.dual_agent:DualAgentPPO"


def test_method_switches_are_typed_and_a_contradicting_flag_is_an_error() -> None:
  from dataclasses import fields

  from cwi.variants import StageSwitches

  switch_names = {f.name for f in fields(StageSwitches)}
  option_names = {f.name for f in fields(TrainOptions)}
  assert switch_names <= option_names  # every switch is an option; run options are not switches
  assert not {"robot", "num_envs", "max_iterations", "seed", "device"} & switch_names
  for m in METHODS.values():
    assert isinstance(m.teacher, StageSwitches) and isinstance(m.student, StageSwitches)
  # A flag the method sets anyway, or left at its default, is fine; a contradicting one is named.
  assert stage_options("no-amp", TrainOptions(amp="none")).amp == "none"
  with pytest.raises(ValueError, match=r"--amp 'single' contradicts --method no-amp.*amp = 'none'"):
    stage_options("no-amp", TrainOptions(amp="single"))
  with pytest.raises(ValueError, match=r"--distillation 'bc' contradicts --method homie"):
    stage_options("homie", TrainOptions(stage="student", distillation="bc"))


def test_single_stage_and_missing_methods_are_refused_by_name() -> None:
  with pytest.raises(ValueError, match="no teacher stage"):
    stage_options("no-distill", TrainOptions(stage="teacher"))
  for name in (n for n, m in METHODS.items() if not m.implemented):
    with pytest.raises(NotImplementedError, match=name):
      method(name)
  with pytest.raises(ValueError, match="known: cwi"):
    method("cwii")


def test_no_amass_up_trains_on_homie_s_curriculum_targets(oli_dataset) -> None:
  """w/o AMASS-up's random upper targets are HOMIE's (the paper: "as in HOMIE"): the curriculum
  targets, starting next to q0 and widened by the reward-triggered ramp-up, not uniform draws over
  the joint limits from the first step; evaluation keeps M_u."""
  from cwi.baselines import homie
  from cwi.env.commands import UPPER_COMMAND
  from cwi.tasks.env_cfg import make_env_cfg
  from cwi.variants import configure_env

  for stage in ("teacher", "student"):
    options = stage_options("no-amass-up", TrainOptions(stage=stage, teacher="t.pt"))
    cfg = make_env_cfg("oli", stage, oli_dataset, 2)
    cfg.commands[UPPER_COMMAND].source = options.upper_reference  # as `cwi train` does
    configure_env("no-amass-up", cfg, stage, training=True)
    upper = cfg.commands[UPPER_COMMAND]
    assert isinstance(upper, homie.HomieUpperReferenceCommandCfg), type(upper)
    assert (upper.source, upper.initial_ratio) == ("random_joints", 0.0)
    assert cfg.curriculum[homie.CURRICULUM_TERM].func is homie.upper_ratio_curriculum
    # Only the targets change: CWI's actions and rewards stay (no PD upper body, no squat term).
    assert homie.UPPER_PD_ACTION not in cfg.actions
    assert homie.KNEE_HEIGHT_TERM not in cfg.rewards
  evaluated = make_env_cfg("oli", "student", oli_dataset, 2)
  configure_env("no-amass-up", evaluated, "student", training=False)
  assert type(evaluated.commands[UPPER_COMMAND]).__name__ == "UpperReferenceCommandCfg"
  assert homie.CURRICULUM_TERM not in evaluated.curriculum


def test_no_amass_up_training_runs_the_curriculum(tmp_path, oli_dataset) -> None:
  """One teacher iteration of w/o AMASS-up: the curriculum's state (HOMIE's ratio) is in the
  checkpoint, so the curriculum term ran in `cwi train`."""
  import torch

  from cwi.env.commands import UPPER_COMMAND
  from cwi.learning.runner import ENV_TERM_STATE
  from cwi.scripts.train import run_training
  from tests.helpers import small_run

  result = run_training(
    small_run(tmp_path, oli_dataset, stage="teacher", method="no-amass-up"), log=lambda _: None
  )
  saved = torch.load(result.checkpoint, weights_only=False)
  assert saved["infos"][ENV_TERM_STATE][UPPER_COMMAND] == {"ratio": 0.0, "last_check": 0}
