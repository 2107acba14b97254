"""HOMIE* (`cwi.baselines.homie`): the action-ratio curriculum and its targets, forced squats, the
knee/height squat penalty, the PD upper body, per-hand payloads and the mirror of the env's
observations, directly; and `cwi train --method homie` trains two iterations on Oli (4 envs, CPU)
and is evaluated by `cwi eval`."""

from __future__ import annotations

import dataclasses
import json
from types import SimpleNamespace

import pytest
import torch
import yaml

from cwi.baselines import homie
from cwi.baselines.symmetry import EnvMirror, mirror_augmentation
from cwi.env.commands import LOCO_COMMAND, UPPER_COMMAND, force_squat_goals, sample_locomotion_goals
from cwi.robots import get_robot
from tests.helpers import small_run


def test_ramp_up_rises_only_above_the_threshold_and_stops_at_one() -> None:
  assert homie.ramp_up(0.3, 0.79) == 0.3
  assert homie.ramp_up(0.3, 0.8) == 0.3
  assert homie.ramp_up(0.3, 0.81) == pytest.approx(0.35)
  assert homie.ramp_up(0.98, 1.0) == 1.0
  assert homie.ramp_up(1.0, 1.0) == 1.0


def _stub_env(episode_sums: torch.Tensor) -> SimpleNamespace:
  targets = SimpleNamespace(ratio=0.0, last_check=0)
  return SimpleNamespace(
    command_manager=SimpleNamespace(get_term=lambda _: SimpleNamespace(random_targets=targets)),
    reward_manager=SimpleNamespace(
      _episode_sums={"lin_vel_xy": episode_sums},
      get_term_cfg=lambda _: SimpleNamespace(weight=3.0),
    ),
    common_step_counter=0,
    max_episode_length=1000,
    max_episode_length_s=20.0,
    targets=targets,
  )


def test_the_curriculum_checks_once_per_episode_length_on_the_resetting_envs() -> None:
  # Episode sums of the weighted (x dt) reward: 3.0 per second for 20 s is perfect tracking.
  sums = torch.tensor([57.0, 57.0, 6.0])  # 95 %, 95 %, 10 % of the maximum
  env = _stub_env(sums)
  good, bad = torch.tensor([0, 1]), torch.tensor([2])
  for counter, ids, expected in (
    (500, good, 0.0),  # not due yet
    (1000, good, 0.05),
    (1500, good, 0.05),  # checked at 1000 already
    (2000, bad, 0.05),  # due, but the reward is low
    (2500, good, 0.05),
    (3000, good, 0.10),
  ):
    env.common_step_counter = counter
    assert float(homie.upper_ratio_curriculum(env, ids)) == pytest.approx(expected)
  for counter in range(4000, 40_000, 1000):
    env.common_step_counter = counter
    homie.upper_ratio_curriculum(env, good)
  assert env.targets.ratio == 1.0


def test_curriculum_targets_widen_with_the_ratio_and_stay_in_range() -> None:
  gen = torch.Generator().manual_seed(0)
  q0, low, high = torch.tensor([0.0, 0.5]), torch.tensor([-1.0, -0.5]), torch.tensor([2.0, 1.0])
  spread = {}
  for ratio in (0.0, 0.5, 1.0):
    t = homie.curriculum_targets(q0, low, high, 20_000, ratio, gen)
    assert bool(((t >= low) & (t <= high)).all())
    assert bool((t < q0).any() & (t > q0).any())  # both sides
    spread[ratio] = float(((t - q0).abs() / (high - low)).mean())
  assert spread[0.0] < 0.02 < spread[0.5] < spread[1.0]
  s = homie.sample_range_ratio((20_000,), 1.0, gen)
  assert float(s.max()) <= 1.0 and float(s.mean()) == pytest.approx(0.25, abs=0.02)


def test_a_third_of_the_goals_are_forced_into_squats() -> None:
  gen = torch.Generator().manual_seed(1)
  ranges = get_robot("oli").command_ranges
  goals, standing = sample_locomotion_goals(30_000, ranges, 0.0, gen)
  assert not standing.any()
  force_squat_goals(goals, standing, 1.0 / 3.0, (0.2, 0.8), gen)
  assert float(standing.float().mean()) == pytest.approx(1.0 / 3.0, abs=0.01)
  assert bool((goals[standing, :3] == 0.0).all())
  heights = goals[standing, 3]
  assert float(heights.min()) >= 0.2 and float(heights.max()) <= 0.8
  assert float(heights.mean()) == pytest.approx(0.5, abs=0.01)
  with pytest.raises(ValueError, match="share"):
    force_squat_goals(goals, standing, 1.5, (0.2, 0.8))


def test_the_squat_penalty_couples_knee_bend_and_height_error() -> None:
  knees = torch.tensor([[0.5, 0.5], [0.0, 0.0], [0.0, 0.0], [1.0, 0.25]])
  error = torch.tensor([0.3, 0.0, 0.2, -0.2])
  penalty = homie.knee_height_penalty(knees, error)
  torch.testing.assert_close(penalty, torch.tensor([0.0, 0.0, 0.2, 0.15]))


def test_the_method_s_env_changes_by_stage_and_mode(oli_dataset) -> None:
  from cwi.tasks.env_cfg import make_env_cfg

  evaluation = make_env_cfg("oli", "student_joint", oli_dataset, 4)
  homie.configure_env(evaluation, "student", training=False)
  assert set(evaluation.actions) == {"joint_pos", homie.UPPER_PD_ACTION}
  assert evaluation.actions["joint_pos"].actuator_names == get_robot("oli").lower_joints
  # The protocol's reference, goals, rewards and randomisation stay the shared ones.
  assert evaluation.commands[UPPER_COMMAND].source == "m_u"
  assert evaluation.commands[LOCO_COMMAND].forced_squat_share == 0.0
  assert homie.KNEE_HEIGHT_TERM not in evaluation.rewards and not evaluation.curriculum
  plain = make_env_cfg("oli", "student_joint", oli_dataset, 4)
  homie.configure_env(plain, "student", training=True)
  assert isinstance(plain.commands[UPPER_COMMAND], homie.HomieUpperReferenceCommandCfg)
  assert plain.commands[UPPER_COMMAND].source == "random_joints"
  assert list(plain.commands)[-1] == UPPER_COMMAND  # its reset still runs last
  assert plain.commands[LOCO_COMMAND].forced_squat_share == pytest.approx(1.0 / 3.0)
  assert plain.rewards[homie.KNEE_HEIGHT_TERM].weight == homie.KNEE_HEIGHT_WEIGHT
  assert homie.CURRICULUM_TERM in plain.curriculum and "hand_payload" in plain.events


@pytest.fixture(scope="module")
def homie_env(oli_dataset):
  """A 4-env HOMIE* training env of Oli (randomisation on)."""
  from mjlab.rl import RslRlVecEnvWrapper

  from cwi.env.grouped import CwiRlEnv
  from cwi.tasks.env_cfg import make_env_cfg

  cfg = make_env_cfg("oli", "student_joint", oli_dataset, 4)
  cfg.seed = 3
  homie.configure_env(cfg, "student", training=True)
  env = RslRlVecEnvWrapper(CwiRlEnv(cfg, device="cpu"))
  yield env
  env.close()


def test_the_policy_drives_the_legs_and_pd_the_upper_body(homie_env) -> None:
  base = homie_env.unwrapped
  spec = get_robot("oli")
  assert homie_env.num_actions == len(spec.lower_joints)
  upper = base.command_manager.get_term(UPPER_COMMAND)
  assert isinstance(upper.random_targets, homie.HomieUpperTargets)
  robot = base.scene["robot"]
  ids, _ = robot.find_joints(spec.upper_joints, preserve_order=True)
  for _ in range(3):
    commanded = upper.joint_pos.clone()  # the reference in force during the next step
    homie_env.step(torch.zeros(4, homie_env.num_actions))
    target = robot.data.joint_pos_target[:, ids] + robot.data.encoder_bias[:, ids]
    torch.testing.assert_close(target, commanded)
  assert float(base.curriculum_manager._curriculum_state[homie.CURRICULUM_TERM]) == 0.0


def test_each_hand_gets_its_own_payload_within_range(homie_env) -> None:
  from cwi.env.randomization import HAND_PAYLOAD_KG, hand_payload_bodies

  base = homie_env.unwrapped
  robot = base.scene["robot"]
  ids, names = robot.find_bodies(hand_payload_bodies(get_robot("oli")), preserve_order=True)
  assert names == ["left_wrist_roll_link", "right_wrist_roll_link"]
  global_ids = robot.indexing.body_ids[ids].long()
  added = (
    base.sim.model.body_mass[:, global_ids] - base.sim.get_default_field("body_mass")[global_ids]
  )
  low, high = HAND_PAYLOAD_KG
  assert added.shape == (4, 2)
  assert bool(((added >= low - 1e-6) & (added <= high + 1e-6)).all())
  assert bool((added[:, 0] != added[:, 1]).all())  # independent per hand
  assert len(set(added[:, 0].tolist())) == 4  # and per env


def test_the_mirror_of_the_env_s_observations_and_actions_is_an_involution(homie_env) -> None:
  obs = homie_env.get_observations().select("student_joint", "critic")
  actions = torch.randn(4, homie_env.num_actions)
  obs2, actions2 = mirror_augmentation(homie_env, obs, actions)
  assert obs2.batch_size[0] == 8 and actions2.shape == (8, homie_env.num_actions)
  mirror = EnvMirror.of(homie_env)
  for group in ("student_joint", "critic"):
    once = obs2[group][4:]
    assert not torch.allclose(once, obs[group])
    back = mirror.observations(obs2[4:])[group]
    torch.testing.assert_close(back, obs[group], atol=1e-4, rtol=1e-4)
  torch.testing.assert_close(mirror.actions(actions2[4:]), actions)
  with pytest.raises(KeyError, match="no observation layout"):
    mirror.observations(obs.set("unknown", torch.zeros(4, 1)))


def test_homie_trains_two_iterations_and_is_evaluated(tmp_path, oli_dataset) -> None:
  from cwi.evaluation.protocol import EvalOptions, run_eval
  from cwi.scripts.train import run_training

  options = small_run(
    tmp_path / "logs",
    oli_dataset,
    stage="student",
    method="homie",
    max_iterations=2,
    num_steps_per_env=8,
    save_interval=2,
  )
  result = run_training(options, log=lambda _: None)
  summary = json.loads((result.run_dir / "summary.json").read_text())
  assert summary["task"] == "Cwi-Student-Oli-Joint" and summary["options"]["method"] == "homie"
  # mjlab writes tuples with python tags.
  agent = yaml.unsafe_load((result.run_dir / "params" / "agent.yaml").read_text())
  symmetry = agent["algorithm"]["symmetry_cfg"]
  assert symmetry["use_data_augmentation"] and symmetry["use_mirror_loss"]
  saved = torch.load(result.checkpoint, weights_only=False)
  assert "amp_state_dict" not in saved
  scores = run_eval(
    EvalOptions(
      checkpoint=str(result.checkpoint), episodes=4, episode_s=0.5, dataset=str(oli_dataset)
    ),
    log=lambda _: None,
  )
  assert 0.0 <= scores["metrics"]["SR"] <= 100.0
  assert scores["metrics"]["p_err_mm"] is not None
  # The curriculum is in the checkpoint and `--resume` goes on from it (here a ratio of 0.35).
  from cwi.learning.runner import ENV_TERM_STATE

  assert saved["infos"][ENV_TERM_STATE][UPPER_COMMAND]["ratio"] == 0.0
  saved["infos"][ENV_TERM_STATE][UPPER_COMMAND]["ratio"] = 0.35
  resume_from = tmp_path / "ramped.pt"
  torch.save(saved, resume_from)
  resumed = run_training(
    dataclasses.replace(options, resume=str(resume_from), max_iterations=1), log=lambda _: None
  )
  state = torch.load(resumed.checkpoint, weights_only=False)["infos"][ENV_TERM_STATE]
  assert state[UPPER_COMMAND]["ratio"] >= 0.35
  # `cwi play` builds its env with the method's actions, as eval does (12 actions, not 31).
  from cwi.cli import main

  play = ["--checkpoint", str(result.checkpoint), "--viewer", "none", "--steps", "3"]
  play += ["--num-envs", "1", "--device", "cpu", "--dataset", str(oli_dataset)]
  assert main(["play", "Cwi-Student-Oli-Joint", *play]) == 0
  # Its policy drives the legs only: export refuses it by name instead of writing a broken file.
  from cwi.deploy.export import ExportOptions, export_policy

  with pytest.raises(ValueError, match="acts on 12 of the 31 joints"):
    export_policy(
      ExportOptions(str(result.checkpoint), out=str(tmp_path / "x"), dataset=str(oli_dataset)),
      log=lambda _: None,
    )
  assert not (tmp_path / "x").exists()
