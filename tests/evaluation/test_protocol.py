"""`cwi eval` on a real (one-iteration) teacher checkpoint: the protocol runs on the held-out
references, writes its JSON with provenance and prints the table; the reference hand frames are
recovered exactly from their keypoints; bad input is named."""

from __future__ import annotations

import json
import math

import pytest
import torch

from cwi.cli import main
from cwi.env.mdp import hand_frames_from_keypoints, kabsch_rotation
from cwi.evaluation.protocol import EvalOptions, EvalProtocol, run_eval
from cwi.metric_catalogue import CATALOGUE


def test_hand_frames_are_recovered_from_their_keypoints() -> None:
  torch.manual_seed(0)
  q, _ = torch.linalg.qr(torch.randn(5, 2, 3, 3))
  rot = q * torch.sign(torch.linalg.det(q))[..., None, None]  # proper rotations
  origin = torch.randn(5, 2, 3)
  offsets = torch.randn(2, 3, 3) * 0.05
  points = origin[..., None, :] + torch.einsum("nhij,hpj->nhpi", rot, offsets)
  found_origin, found_rot = hand_frames_from_keypoints(points, offsets)
  assert torch.allclose(found_rot, rot, atol=1e-5)
  assert torch.allclose(found_origin, origin, atol=1e-5)
  assert torch.allclose(kabsch_rotation(offsets.expand_as(points), points), rot, atol=1e-5)


def test_eval_runs_the_protocol_and_writes_its_json(tmp_path, oli_dataset, oli_teacher_run, capsys):
  out = tmp_path / "eval.json"
  options = EvalOptions(
    checkpoint=str(oli_teacher_run.checkpoint),
    episodes=3,
    episode_s=0.4,
    dataset=str(oli_dataset),
    out=str(out),
  )
  result = run_eval(options)
  assert json.loads(out.read_text()) == json.loads(json.dumps(result))
  assert result["task"] == "Cwi-Teacher-Oli"  # read from the run's summary.json
  assert result["protocol"]["upper_reference_split"] == "eval"
  assert result["checkpoint"]["iteration"] == 0 and len(result["checkpoint"]["sha256_16"]) == 16
  metrics = result["metrics"]
  assert 0.0 <= metrics["SR"] <= 100.0
  for name in ("p_err_mm", "R_err_rad", "p_ee_mm", "R_ee_rad", "v_err", "omega_err", "h_err_mm"):
    assert math.isfinite(metrics[name]) and metrics[name] >= 0.0, name
  intervals = result["metrics_ci95"]
  assert set(intervals) == set(metrics)
  for name in ("SR", "p_err_mm", "v_err", "h_err_mm", "q_ddot_p95"):
    lo, hi = intervals[name]
    assert lo <= hi and math.isfinite(lo) and math.isfinite(hi), name
  assert intervals["d_dtw"] is None  # 0.4 s episodes: no DTW window, no value, no interval
  assert result["protocol"]["bootstrap"]["resamples"] == 1000
  assert result["protocol"]["bootstrap"]["seed"] == 0
  printed = capsys.readouterr().out
  assert all(name in printed for name in CATALOGUE)
  assert "95 % CI" in printed and f"[{intervals['v_err'][0]:.4g}, " in printed


def test_default_episode_counts_follow_the_device() -> None:
  assert EvalProtocol().num_episodes() == 64
  assert EvalProtocol(device="cuda:0").num_episodes() == 4096
  assert EvalProtocol(episodes=8, device="cuda:0").num_episodes() == 8


def test_bad_input_is_named(tmp_path, capsys) -> None:
  missing = tmp_path / "model.pt"
  assert main(["eval", "--checkpoint", str(missing)]) == 2
  assert str(missing) in capsys.readouterr().err
  orphan = tmp_path / "orphan.pt"
  torch.save({"actor_state_dict": {}}, orphan)
  with pytest.raises(ValueError, match="--task"):
    run_eval(EvalOptions(checkpoint=str(orphan)))


FORCED_FALL_STEP = 110
"""Envs 0 and 1 are made to fall after this many steps: past one 100-frame DTW window."""


def test_d_dtw_scores_each_episode_with_the_goal_kind_it_started_with(
  tmp_path, oli_dataset, oli_teacher_run, monkeypatch
):
  """Every episode the rollout starts with walks; every goal drawn after that (an env that falls
  and restarts, and every env timed out on the last step) is a squat goal. So d_dtw must equal
  the walk-clip score of the recorded episodes; the flag read after the rollout says squat."""
  from mjlab.managers.termination_manager import TerminationTermCfg

  from cwi.env import commands
  from cwi.env.data import library_paths
  from cwi.evaluation import metrics, protocol
  from cwi.tasks import env_cfg

  started = {"rollout": False}
  sample = commands.sample_locomotion_goals

  def kind_by_phase(num, ranges, share, generator=None):
    return sample(num, ranges, 1.0 if started["rollout"] else 0.0, generator)

  def forced_fall(env) -> torch.Tensor:
    first_two = torch.arange(env.num_envs, device=env.device) < 2
    return first_two & (env.episode_length_buf == FORCED_FALL_STEP)

  make_cfg = env_cfg.make_env_cfg

  def make_cfg_with_falls(*args, **kwargs):
    cfg = make_cfg(*args, **kwargs)
    # Only the forced falls end episodes early (an untrained policy's own falls come too soon).
    cfg.terminations = {
      "time_out": cfg.terminations["time_out"],
      "forced_fall": TerminationTermCfg(func=forced_fall),
    }
    return cfg

  recorded = {}
  rollout = protocol.rollout

  def spy_rollout(env, policy, steps):
    started["rollout"] = True
    recorded.update(rollout(env, policy, steps))
    return recorded

  monkeypatch.setattr(commands, "sample_locomotion_goals", kind_by_phase)
  monkeypatch.setattr(env_cfg, "make_env_cfg", make_cfg_with_falls)
  monkeypatch.setattr(protocol, "rollout", spy_rollout)
  options = EvalOptions(
    checkpoint=str(oli_teacher_run.checkpoint),
    episodes=4,
    episode_s=2.4,  # 120 steps: one full window per episode that lasts
    dataset=str(oli_dataset),
    out=str(tmp_path / "eval.json"),
  )
  result = run_eval(options, log=lambda _: None)
  assert recorded["fell"][:, :2].any(axis=0).all()  # envs 0 and 1 fell and restarted
  clips = protocol.reference_clips(library_paths(oli_dataset))
  lower, alive, ids = recorded["lower_joint_pos"], recorded["alive"], recorded["episode_id"]
  walk = metrics.lower_body_dtw(lower, alive, ids, clips["walk"])
  squat = metrics.lower_body_dtw(lower, alive, ids, clips["squat"])
  # The kinds are told apart: the two scores differ (~2e-4 rad on the synthetic clips: an untrained
  # policy is about as far from both) far beyond the 1e-9 tolerance d_dtw is checked to below.
  assert math.isfinite(walk) and abs(walk - squat) > 1e-6
  assert result["metrics"]["d_dtw"] == pytest.approx(walk, rel=1e-9)
  lo, hi = result["metrics_ci95"]["d_dtw"]
  assert lo <= walk <= hi  # 4 episodes, each scored against the walk clips


def test_a_crafted_checkpoint_is_refused_before_its_payload_runs(tmp_path, capsys) -> None:
  from tests.test_runs import crafted_checkpoint

  path, marker = crafted_checkpoint(tmp_path)
  assert main(["eval", "--checkpoint", str(path), "--task", "Cwi-Teacher-Oli"]) == 2
  err = capsys.readouterr().err.strip()
  assert err.startswith(f"error: {path}: refused") and "\n" not in err
  assert not marker.exists()


def test_a_bad_summary_is_named_with_its_field(tmp_path, capsys) -> None:
  path = tmp_path / "model_0.pt"
  torch.save({"actor_state_dict": {}, "iter": 0}, path)
  (tmp_path / "summary.json").write_text('{"task": 42}')
  assert main(["eval", "--checkpoint", str(path)]) == 2
  err = capsys.readouterr().err.strip()
  assert f"{tmp_path / 'summary.json'}: field 'task'" in err and "got 42" in err
