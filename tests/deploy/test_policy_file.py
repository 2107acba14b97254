"""The policy.json schema on its own: a round trip, version 1 files, and errors that name the field
(the export-based cases are in test_sim2sim.py)."""

from __future__ import annotations

import json
import re

import pytest

from cwi.deploy.policy_file import (
  V1_SENSOR_NOISE,
  FallLimits,
  ObservationLayout,
  ObservationTerm,
  OnnxFile,
  PolicyFile,
  PolicyFileError,
  PolicyJoint,
)


def _policy() -> PolicyFile:
  joints = tuple(
    PolicyJoint(f"j{i}", "lower", 100.0, 2.0, 0.1 * i, 0.25, -1.0, 1.0, 50.0, 20.0, 0.01)
    for i in range(3)
  )
  terms = (
    ObservationTerm("joint_pos", 0, 6, 2, 3, "oldest first"),
    ObservationTerm("loco_command", 6, 4, 1, 4),
  )
  return PolicyFile(
    robot="toy",
    task="Cwi-Student-Toy",
    observation=ObservationLayout("student", 10, terms),
    joints=joints,
    physics_dt_s=0.005,
    decimation=4,
    command_ranges={k: (-1.0, 1.0) for k in ("lin_vel_x", "lin_vel_y", "ang_vel_z")}
    | {"base_height": (0.3, 0.9)},
    onnx=OnnxFile("policy.onnx"),
    fall=FallLimits(0.25, 1.2),
    sensor_noise={
      "base_ang_vel": 0.1,
      "projected_gravity": 0.02,
      "joint_pos": 0.0,
      "joint_vel": 1.0,
    },
  )


def test_round_trip_through_json() -> None:
  policy = _policy()
  text = json.dumps(policy.to_json())
  again = PolicyFile.from_json(json.loads(text))
  assert again == policy
  assert again.control_period_s == pytest.approx(0.02) and again.num_actions == 3


def test_version_1_files_are_read_with_their_noise_widths() -> None:
  data = _policy().to_json()
  del data["sensor_noise"]
  data["version"] = 1
  assert PolicyFile.from_json(data).sensor_noise == V1_SENSOR_NOISE
  data["version"] = 2
  with pytest.raises(PolicyFileError, match="field 'sensor_noise' is missing"):
    PolicyFile.from_json(data, source="p.json")


@pytest.mark.parametrize(
  "edit, message",
  [
    (lambda d: d["joints"][1].update(name="j0"), "joint 'j0' is listed twice"),
    (lambda d: d["joints"][0].update(lower=2.0), "field 'joints[0]': lower 2.0 > upper 1.0"),
    (lambda d: d.update(control_period_s=0.03), "field 'control_period_s' = 0.03"),
    (lambda d: d["observation"]["terms"][0].update(frame_size=2), "expected frame_size x history"),
    (lambda d: d["observation"]["terms"][1].update(offset=5), "expected 6 (terms are consecutive)"),
    (lambda d: d.update(physics_dt_s=True), "field 'physics_dt_s': expected a finite number"),
    (lambda d: d["command_ranges"].update(lin_vel_x=[1.0, -1.0]), "command_ranges.lin_vel_x"),
  ],
)
def test_bad_fields_are_named(edit, message) -> None:
  data = _policy().to_json()
  edit(data)
  with pytest.raises(PolicyFileError, match=re.escape(message)) as err:
    PolicyFile.from_json(data, source="export/policy.json")
  assert str(err.value).startswith("export/policy.json: ")


def test_unreadable_files_are_named(tmp_path) -> None:
  path = tmp_path / "policy.json"
  path.write_bytes(b"\xff\xfe{")
  with pytest.raises(PolicyFileError, match="not UTF-8"):
    PolicyFile.load(path)
  path.write_text("[1, 2]")
  with pytest.raises(PolicyFileError, match="expected a JSON object"):
    PolicyFile.load(path)
