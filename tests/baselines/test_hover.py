"""HOVER* (`cwi.baselines.hover`): the full-body teacher's goal, observation and reward from the
reference clip, the masked 25-frame student interface, the fixed evaluation interface, old
libraries refused by name, and two iterations of each stage, evaluation and export on the CPU."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
import yaml

from cwi.baselines import hover
from cwi.datasets.lower import KINDS
from cwi.env.commands import GOAL_FIELDS, LOCO_COMMAND, UPPER_COMMAND
from cwi.env.grouped import term_groups
from cwi.env.masks import MASK_COMMAND
from cwi.env.randomization import RandomizationCfg
from cwi.learning.options import TrainOptions
from cwi.robots import get_robot
from cwi.scripts.train import run_training
from cwi.tasks.env_cfg import STUDENT_HISTORY, make_env_cfg
from cwi.variants import configure_env, method, stage_options
from tests.helpers import small_run

SPEC = get_robot("oli")
N_LOWER = len(SPEC.lower_joints)


def _cfg(dataset, variant: str, stage: str, training: bool):
  cfg = make_env_cfg("oli", variant, dataset, 4, randomization=RandomizationCfg(enabled=False))
  configure_env("hover", cfg, stage, training)
  return cfg


@pytest.fixture(scope="module")
def student_env(oli_dataset):
  """A HOVER* student training env (which also computes the teacher's groups and rewards)."""
  from cwi.env.grouped import CwiRlEnv

  env = CwiRlEnv(_cfg(oli_dataset, "student", "student", True), device="cpu")
  env.reset()
  zeros = torch.zeros(env.num_envs, env.action_manager.total_action_dim)
  for _ in range(3):
    obs, *_ = env.step(zeros)
  env.last_obs = obs
  yield env
  env.close()


def test_teacher_tracks_the_clip_whole_body_in_its_clip_episodes(student_env) -> None:
  env = student_env
  upper = env.command_manager.get_term(UPPER_COMMAND)
  loco = env.command_manager.get_term(LOCO_COMMAND)
  follows = loco.follows_reference
  height, vx, vy, yaw = upper.ref["base_state"].unbind(-1)
  box = torch.tensor([getattr(SPEC.command_ranges, f) for f in GOAL_FIELDS])
  want = torch.stack([vx, vy, yaw, height], -1).clamp(box[:, 0], box[:, 1])
  goal = env.command_manager.get_command(LOCO_COMMAND)
  assert torch.equal(goal[follows], want[follows])
  # The other episodes' goals are box goals (the evaluation's distribution), not the clip's.
  assert bool(((goal >= box[:, 0]) & (goal <= box[:, 1])).all())
  # The teacher's (and critic's) last inputs: the clip's leg reference where the episode tracks
  # the clip (zeros elsewhere), then that flag; nothing else changed.
  teacher_terms = env.observation_manager.active_terms["teacher"]
  assert teacher_terms[-2:] == [hover.LOWER_REFERENCE_TERM, hover.REFERENCE_GOAL_TERM]
  assert env.observation_manager.group_obs_term_dim["teacher"][-2:] == [(N_LOWER,), (1,)]
  obs = env.last_obs["teacher"]
  legs = upper.ref["lower_joint_pos"] * follows[:, None]
  assert torch.equal(obs[:, -N_LOWER - 1 : -1], legs)
  assert torch.equal(obs[:, -1], follows.float())
  plain = make_env_cfg("oli", "teacher", num_envs=1).observations["teacher"].terms
  assert teacher_terms == [*plain, hover.LOWER_REFERENCE_TERM, hover.REFERENCE_GOAL_TERM]
  # Leg tracking: the upper DoF term's form and weight, in the loco group, in clip episodes.
  term = env.reward_manager.get_term_cfg(hover.LOWER_DOF_TERM)
  assert term.weight == 2.0 and term_groups({hover.LOWER_DOF_TERM: term}) == {
    "lower_dof_pos": "loco"
  }
  q = env.scene["robot"].data.joint_pos[:, term.params["asset_cfg"].joint_ids]
  err = ((q - upper.ref["lower_joint_pos"]) ** 2).sum(-1)
  got = hover.lower_dof_pos_term(env, term.params["asset_cfg"])
  assert torch.allclose(got, torch.exp(-err) * follows)


def test_training_mixes_clip_episodes_starting_from_the_clip_and_box_goal_episodes(
  student_env,
) -> None:
  """HOVER* trains on both goal distributions: clip episodes (goal and start state from the
  clip's own lower body) and box goals as evaluated (start from M_l, as every method)."""
  env = student_env
  cfg = env.cfg.commands[LOCO_COMMAND]
  assert (cfg.source, cfg.reference_share) == ("mixed", hover.REFERENCE_SHARE)
  upper = env.command_manager.get_term(UPPER_COMMAND)
  loco = env.command_manager.get_term(LOCO_COMMAND)
  mask = env.command_manager.get_term(MASK_COMMAND)
  robot = env.scene["robot"]
  data = robot.data
  legs = [robot.joint_names.index(j) for j in SPEC.lower_joints]
  lower_joint_bits = mask.layout.slices()["lower", "joints"]
  noise = upper.cfg.reset.joint_pos_noise_rad + 1e-5
  seen = set()
  torch.manual_seed(3)
  for _ in range(5):
    env.reset()
    writer = upper.writer
    for e in range(env.num_envs):
      clip = bool(loco.follows_reference[e])
      seen.add(clip)
      assert bool(writer.from_clip[e]) == clip and bool(writer.has_history[e]) != clip
      base_z = data.root_link_pos_w[e, 2] - env.scene.env_origins[e, 2]
      if clip:
        want_legs = upper.ref["lower_joint_pos"][e]
        want_height = upper.ref["base_state"][e, 0]
      else:
        lib = writer.libraries[KINDS[int(writer.start_kind[e])]]
        want_legs = lib.fields["joint_pos"][writer.start_frame[e]]
        want_height = lib.fields["base_height"][writer.start_frame[e]]
        # No clip to show the legs: the student's lower joint references stay masked.
        assert mask.mask[e, lower_joint_bits].abs().sum() == 0
      assert (data.joint_pos[e, legs] - want_legs).abs().max() <= noise
      assert torch.isclose(base_z, want_height, atol=1e-5)
  assert seen == {True, False}


def test_student_sees_25_frames_and_the_masked_command(student_env) -> None:
  env = student_env
  manager = env.observation_manager
  names = manager.active_terms["student"]
  dims = dict(zip(names, manager.group_obs_term_dim["student"], strict=True))
  assert names[-3:] == [hover.MASKED_COMMAND_TERM, hover.MASK_TERM, "head_command"]
  assert dims["joint_pos"] == (hover.HOVER_HISTORY * SPEC.num_actions,)
  assert dims[hover.MASKED_COMMAND_TERM] == (18 + 17 + 4 + N_LOWER,)
  assert dims[hover.MASK_TERM] == (2 + 17 + 4 + N_LOWER,)
  upper = env.command_manager.get_term(UPPER_COMMAND)
  mask = env.command_manager.get_term(MASK_COMMAND)
  full = torch.cat(
    [
      upper.hand_keypoints,
      upper.joint_pos,
      env.command_manager.get_command(LOCO_COMMAND),
      upper.ref["lower_joint_pos"],
    ],
    -1,
  )
  got = hover.masked_command(env)
  assert torch.equal(got, full * mask.value_mask)
  assert got[mask.value_mask == 0].abs().max() == 0
  assert torch.equal(hover.command_mask(env), mask.mask)


def test_masks_are_constant_within_an_episode_and_redrawn_at_reset(student_env) -> None:
  env = student_env
  term = env.command_manager.get_term(MASK_COMMAND)
  before = term.mask.clone()
  length = env.episode_length_buf.clone()
  env.step(torch.zeros(env.num_envs, env.action_manager.total_action_dim))
  running = env.episode_length_buf > length
  assert torch.equal(term.mask[running], before[running])
  seen = set()
  for _ in range(10):
    term.reset(torch.tensor([0]))
    seen.add(tuple(term.mask[0].tolist()))
  assert len(seen) > 1 and torch.equal(term.mask[1:][running[1:]], before[1:][running[1:]])


def test_evaluation_uses_the_shared_goals_and_the_deployable_mask(oli_dataset) -> None:
  cfg = _cfg(oli_dataset, "student", "student", training=False)
  assert cfg.commands[LOCO_COMMAND].source == "uniform"
  assert cfg.commands[MASK_COMMAND].training is False
  assert cfg.commands[MASK_COMMAND].upper_joints is False
  assert list(cfg.commands)[-1] == UPPER_COMMAND
  joint = _cfg(oli_dataset, "student_joint", "student", training=False)
  assert joint.commands[MASK_COMMAND].upper_joints is True
  assert "upper_joint_reference" not in joint.observations["student_joint"].terms
  teacher = _cfg(oli_dataset, "teacher", "teacher", training=True)
  assert MASK_COMMAND not in teacher.commands
  assert teacher.commands[LOCO_COMMAND].source == "mixed"


def test_default_tasks_keep_their_layout(oli_dataset) -> None:
  _cfg(oli_dataset, "student", "student", True)
  plain = make_env_cfg("oli", "student", oli_dataset, 4)
  assert MASK_COMMAND not in plain.commands and hover.LOWER_DOF_TERM not in plain.rewards
  assert plain.observations["student"].terms["joint_pos"].history_length == STUDENT_HISTORY
  assert not plain.commands[UPPER_COMMAND].full_body
  assert plain.commands[LOCO_COMMAND].source == "uniform"


def test_library_without_the_leg_reference_is_refused_by_name(oli_dataset, tmp_path) -> None:
  from cwi.datasets.upper import UpperBodyLibrary
  from cwi.env.reference import UpperReference

  old = tmp_path / "upper_v1"
  shutil.copytree(oli_dataset / "upper", old)
  manifest = json.loads((old / "manifest.json").read_text())
  manifest["version"] = 1
  del manifest["features"]["lower_joint_pos"]
  (old / "manifest.json").write_text(json.dumps(manifest))
  (old / "lower_joint_pos.npy").unlink()
  assert UpperReference(old).num_frames > 0  # CWI's reference still reads it.
  with pytest.raises(ValueError, match=r"lower_joint_pos.*rebuild"):
    UpperReference(old, full_body=True)
  manifest["version"] = 3
  (old / "manifest.json").write_text(json.dumps(manifest))
  with pytest.raises(ValueError, match="version 3"):
    UpperBodyLibrary(old)


def test_bad_stage_is_named(oli_dataset) -> None:
  with pytest.raises(ValueError, match="stage"):
    configure_env("hover", make_env_cfg("oli", "teacher", oli_dataset, 1), "tutor", True)


def test_hover_options() -> None:
  teacher = stage_options("hover", TrainOptions(stage="teacher"))
  student = stage_options("hover", TrainOptions(stage="student", teacher="t.pt"))
  assert (teacher.amp, teacher.single_critic) == ("none", True)
  assert (student.amp, student.distillation) == ("none", "bc")
  assert student.bc is not None and student.bc.kind == "constant" and student.bc.value(999) == 1.0
  assert method("hover").two_stage


def test_hover_trains_evaluates_and_exports(tmp_path, oli_dataset) -> None:
  from cwi.deploy.export import ExportOptions, export_policy
  from cwi.evaluation.protocol import EvalOptions, run_eval

  common = dict(method="hover", max_iterations=2)
  quiet = lambda _: None  # noqa: E731
  teacher = run_training(
    small_run(tmp_path / "logs", oli_dataset, stage="teacher", **common), log=quiet
  )
  saved = torch.load(teacher.checkpoint, weights_only=False)
  assert "amp_state_dict" not in saved
  heads = [v for k, v in saved["critic_state_dict"].items() if k.endswith("weight")][-1]
  assert heads.shape[0] == 1
  student = run_training(
    small_run(
      tmp_path / "logs", oli_dataset, stage="student", teacher=str(teacher.checkpoint), **common
    ),
    log=quiet,
  )
  assert torch.load(student.checkpoint, weights_only=False)["cwi_iteration"] == 2
  summary = json.loads((student.run_dir / "summary.json").read_text())
  assert summary["options"]["method"] == "hover" and summary["task"] == "Cwi-Student-Oli"
  agent = yaml.load((student.run_dir / "params" / "agent.yaml").read_text(), yaml.FullLoader)
  assert agent["algorithm"]["rl_coef"] == 0.0 and agent["algorithm"]["bc"]["kind"] == "constant"
  assert agent["actor"]["distribution_cfg"]["init_std"] == hover.DAGGER_ACTION_STD

  result = run_eval(
    EvalOptions(
      checkpoint=str(student.checkpoint), episodes=2, episode_s=0.2, dataset=str(oli_dataset)
    ),
    log=quiet,
  )
  assert {"SR", "p_err_mm", "v_err"} <= set(result["metrics"])
  meta = export_policy(
    ExportOptions(str(student.checkpoint), out=str(tmp_path / "export"), dataset=str(oli_dataset)),
    log=quiet,
  )
  terms = {t["name"]: t for t in meta["observation"]["terms"]}
  assert terms["joint_pos"]["history"] == hover.HOVER_HISTORY
  assert {hover.MASKED_COMMAND_TERM, hover.MASK_TERM} <= set(terms)


def test_box_goal_masks_hide_the_legs_and_show_the_root() -> None:
  from cwi.env.masks import MaskLayout, draw_masks

  layout = MaskLayout.for_robot("oli")
  where = layout.slices()
  legs = torch.tensor([True, False] * 200)
  gen = torch.Generator().manual_seed(0)
  # element_prob 1: a mode's bits are all on exactly when the mode is on.
  mask = draw_masks(len(legs), layout, element_prob=1.0, generator=gen, lower_joints=legs)
  box, clip = mask[~legs], mask[legs]
  assert box[:, where["lower", "joints"]].sum() == 0
  assert bool((box[:, where["lower", "root"]] == 1).all())
  # Clip episodes keep HOVER's three lower mode patterns.
  patterns = {
    tuple(r)
    for r in clip[:, [where["lower", "root"].start, where["lower", "joints"].start]].tolist()
  }
  assert patterns == {(1.0, 0.0), (0.0, 1.0), (1.0, 1.0)}
