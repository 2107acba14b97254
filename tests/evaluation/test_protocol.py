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
from cwi.evaluation.protocol import METRIC_UNITS, EvalOptions, run_eval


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
  printed = capsys.readouterr().out
  assert all(name in printed for name in METRIC_UNITS)


def test_bad_input_is_named(tmp_path, capsys) -> None:
  missing = tmp_path / "model.pt"
  assert main(["eval", "--checkpoint", str(missing)]) == 2
  assert str(missing) in capsys.readouterr().err
  orphan = tmp_path / "orphan.pt"
  torch.save({"actor_state_dict": {}}, orphan)
  with pytest.raises(ValueError, match="--task"):
    run_eval(EvalOptions(checkpoint=str(orphan)))
