"""`cwi export` on a real (one-iteration) teacher checkpoint: onnxruntime reproduces torch's mean
actions within 1e-5 (normaliser inside the graph), and the metadata describes the input and the
joints; bad input is named."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from cwi.cli import main
from cwi.deploy.export import ExportOptions, export_policy, onnx_matches
from cwi.robots import get_robot


def test_export_matches_torch_and_describes_the_policy(tmp_path, oli_dataset, oli_teacher_run):
  out = tmp_path / "export"
  meta = export_policy(
    ExportOptions(
      checkpoint=str(oli_teacher_run.checkpoint), out=str(out), dataset=str(oli_dataset)
    ),
    log=lambda _: None,
  )
  assert json.loads((out / "policy.json").read_text()) == json.loads(json.dumps(meta))
  spec = get_robot("oli")
  assert [j["name"] for j in meta["joints"]] == list(spec.joint_names)
  layout = meta["observation"]
  assert layout["group"] == "teacher" and layout["size"] == 295
  assert sum(t["size"] for t in layout["terms"]) == layout["size"]
  assert meta["control_period_s"] == spec.policy_dt
  # The teleop's geometry is in the metadata: a deploy machine needs no robot model for it.
  from cwi.deploy.teleop import TeleopConfig

  from_export, from_spec = TeleopConfig.from_metadata(meta), TeleopConfig.from_spec(spec)
  assert np.allclose(from_export.neutral_hand_pos, from_spec.neutral_hand_pos)
  assert from_export.arm_length == pytest.approx(from_spec.arm_length)
  # The scene sim2sim runs loads in plain MuJoCo with every policy joint.
  import mujoco

  scene = mujoco.MjModel.from_xml_path(str(out / meta["scene"]["mjcf"]))
  prefix = meta["scene"]["entity_prefix"]
  for name in spec.joint_names:
    assert mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_JOINT, prefix + name) >= 0, name
  # An independent check of the graph: torch's actor (with its normaliser) vs onnxruntime.
  from tensordict import TensorDict

  from cwi.learning.build import load_actor

  obs = TensorDict({"teacher": torch.zeros(1, 295)}, batch_size=[1])
  actor = load_actor(oli_teacher_run.checkpoint, obs, ("teacher",), spec.num_actions, "cpu")
  session = ort.InferenceSession(str(out / "policy.onnx"), providers=["CPUExecutionProvider"])
  x = torch.randn(1, 295) * 3.0
  with torch.inference_mode():
    expected = actor(TensorDict({"teacher": x}, batch_size=[1])).numpy()
  got = session.run(None, {"obs": x.numpy()})[0]
  assert got.shape == (1, spec.num_actions)
  assert np.abs(got - expected).max() < 1e-5


def test_the_onnx_check_scales_with_the_actions() -> None:
  """A trained student's export was refused at 1.14e-05 from torch on actions of a few units (a
  float32 rounding, not a wrong graph): the bar is atol + rtol x |torch's action| per element."""
  expected = np.array([[2.5, -4.0, 0.0]], dtype=np.float32)
  rounding = expected + np.array([[1.14e-5, -1.5e-5, 0.0]], dtype=np.float32)
  assert onnx_matches(rounding, expected)
  assert not onnx_matches(expected + np.float32(1e-3), expected)  # a wrong graph
  assert not onnx_matches(np.array([[2.5, -4.0, 2e-5]], dtype=np.float32), expected)
  assert not onnx_matches(np.full_like(expected, np.nan), expected)


def test_bad_input_is_named(tmp_path, capsys) -> None:
  missing = tmp_path / "model.pt"
  assert main(["export", "--checkpoint", str(missing)]) == 2
  assert str(missing) in capsys.readouterr().err
