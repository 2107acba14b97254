"""BVH import through the skeleton presets: detection by names, units and axes, the same canonical
motion whatever the exporter's conventions, the rotation convention, mapping files, malformed
files, the real CMU clips, resampling and unit detection."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from cwi.motion.bvh import read_bvh
from cwi.motion.human import (
  CANONICAL_JOINTS,
  CANONICAL_PARENTS,
  REQUIRED_JOINTS,
  HumanMotion,
  MotionFormatError,
)
from cwi.motion.load import load_human_motion
from cwi.motion.presets import (
  KNOWN_UNITS,
  UnknownSkeletonError,
  detect_unit_scale,
  load_mapping,
  preset,
)
from tests.conftest import shared_path
from tests.motion.bvh_factory import (
  AXES,
  LEG_LENGTH_M,
  PRESET_NAMINGS,
  UP_AXIS,
  HumanBvh,
  human_bvh,
)

TOL_M = 1e-6

# (unit, axes, rest) combinations every preset is written in.
COMBOS = (
  ("m", "z_up", "T"),
  ("cm", "y_up", "T"),
  ("cm", "y_up", "A"),
  ("inch", "z_up_facing_minus_y", "A"),
  ("cmu_asf", "y_up", "T"),
)


def _import(tmp_path: Path, clip: HumanBvh, name: str = "clip.bvh", **kwargs) -> HumanMotion:
  return load_human_motion(clip.write(tmp_path / name), **kwargs)


def _truth(clip: HumanBvh, motion: HumanMotion) -> np.ndarray:
  """Ground-truth positions of the motion's joints."""
  return clip.positions[:, [CANONICAL_JOINTS.index(j) for j in motion.joint_names]]


def _distances(positions: np.ndarray) -> np.ndarray:
  """(T, J, J) distances between every pair of joints per frame."""
  return np.linalg.norm(positions[:, :, None] - positions[:, None, :], axis=-1)


def _matrices(wxyz: np.ndarray) -> np.ndarray:
  return (
    Rotation.from_quat(wxyz.reshape(-1, 4)[:, [1, 2, 3, 0]])
    .as_matrix()
    .reshape(*wxyz.shape[:-1], 3, 3)
  )


# --- detection and invariance -------------------------------------------------------------------


@pytest.mark.parametrize(("unit", "axes", "rest"), COMBOS)
@pytest.mark.parametrize("naming", PRESET_NAMINGS)
def test_preset_unit_and_axes_are_detected_and_the_motion_is_the_same(
  tmp_path, naming, unit, axes, rest
):
  clip = human_bvh(naming, unit, axes, rest)
  motion = _import(tmp_path, clip, "clip.bvh")
  reference_clip = human_bvh(naming, "m", "z_up", rest)
  reference = _import(tmp_path, reference_clip, "reference.bvh")

  assert motion.source["skeleton"] == naming
  assert motion.source["unit"] == unit
  assert motion.source["unit_scale_m"] == pytest.approx(KNOWN_UNITS[unit], rel=1e-12)
  assert motion.source["up_axis"] == UP_AXIS[axes]
  assert motion.source["format"] == "bvh"
  assert motion.fps == pytest.approx(60.0)
  assert motion.num_frames == clip.num_frames
  # Every canonical joint is found, whatever extra joints the file has.
  assert motion.joint_names == CANONICAL_JOINTS == reference.joint_names

  # Same motion as the canonical-metres file and as the ground truth: heights and all distances.
  for other in (reference.positions, _truth(clip, motion)):
    np.testing.assert_allclose(motion.positions[..., 2], other[..., 2], atol=TOL_M, rtol=0)
    np.testing.assert_allclose(_distances(motion.positions), _distances(other), atol=TOL_M, rtol=0)
  # Joint rotations relative to their parent's (heading-free) agree for joints with channels.
  own = [
    i
    for i, j in enumerate(motion.joint_names)
    if not clip.joint_of[j].endswith("_end") and CANONICAL_PARENTS[j] is not None
  ]
  parents = [motion.joint_names.index(CANONICAL_PARENTS[motion.joint_names[i]]) for i in own]
  for rotations in (_matrices(motion.rotations), _matrices(reference.rotations)):
    local = np.swapaxes(rotations[:, parents], -1, -2) @ rotations[:, own]
    truth = np.swapaxes(clip.rotations[:, parents], -1, -2) @ clip.rotations[:, own]
    np.testing.assert_allclose(local, truth, atol=1e-8, rtol=0)


def test_factory_files_hold_the_ground_truth(tmp_path):
  """The helper itself: the written file's own forward kinematics, mapped back, is the truth."""
  for naming in (*PRESET_NAMINGS, "custom"):
    for unit, axes, rest in COMBOS:
      clip = human_bvh(naming, unit, axes, rest, frames=6)
      parsed = read_bvh(clip.write(tmp_path / f"{naming}.bvh"))
      pos, _ = parsed.forward_kinematics()
      index = [parsed.joint_names.index(clip.joint_of[j]) for j in CANONICAL_JOINTS]
      canonical = np.einsum("ba,tjb->tja", clip.axes, pos[:, index]) * clip.unit_scale
      np.testing.assert_allclose(canonical, clip.positions, atol=1e-9, rtol=0)
      assert len(parsed.joint_names) > len(CANONICAL_JOINTS) - 2  # extra joints too


def test_rest_pose_lying_in_other_axes_than_the_motion(tmp_path):
  """Rest pose Z-up, world Y-up (the root rotation stands the body up): up comes from the motion."""
  clip = human_bvh("lafan1", "cm", "z_up")
  stand_up = Rotation.from_euler("x", -90.0, degrees=True)  # file +Z (the rest's up) -> +Y
  root = Rotation.from_euler("ZYX", clip.euler_deg[:, 0], degrees=True)
  euler = clip.euler_deg.copy()
  euler[:, 0] = (stand_up * root).as_euler("ZYX", degrees=True)
  lying = replace(clip, root_positions=stand_up.apply(clip.root_positions), euler_deg=euler)
  motion = _import(tmp_path, lying)
  assert motion.source["up_axis"] == "+Y"
  np.testing.assert_allclose(motion.positions, _truth(clip, motion), atol=TOL_M, rtol=0)
  np.testing.assert_allclose(_matrices(motion.rotations)[:, :3], clip.rotations[:, :3], atol=1e-8)


# --- rotation convention and rest frame ---------------------------------------------------------


@pytest.mark.parametrize("rest", ["T", "A"])
@pytest.mark.parametrize(
  ("naming", "unit", "axes"),
  [
    ("cmu", "cmu_asf", "y_up"),
    ("mixamo", "cm", "z_up_facing_minus_y"),
    ("cmu_3dsmax", "m", "z_up"),
  ],
)
def test_rotation_carries_rest_bones_to_the_frame(tmp_path, naming, unit, axes, rest):
  """R[t, j] @ (rest[c] - rest[j]) == positions[t, c] - positions[t, j] for a canonical child c
  that is a direct child of j in the file."""
  clip = human_bvh(naming, unit, axes, rest)
  path = clip.write(tmp_path / "clip.bvh")
  motion = load_human_motion(path)
  parsed = read_bvh(path)
  found = preset(naming).resolve(parsed.joint_names)
  rot = _matrices(motion.rotations)
  checked = []
  for child in motion.joint_names:
    parent = CANONICAL_PARENTS[child]
    if parent is None or parsed.parents[found[child]] != found[parent]:
      continue
    j, c = motion.index(parent), motion.index(child)
    bone = motion.rest_positions[c] - motion.rest_positions[j]
    np.testing.assert_allclose(
      np.einsum("tab,b->ta", rot[:, j], bone),
      motion.positions[:, c] - motion.positions[:, j],
      atol=1e-7,
      err_msg=f"{naming}: {parent} -> {child}",
    )
    checked.append(child)
  assert len(checked) >= 14, checked


@pytest.mark.parametrize("rest", ["T", "A"])
@pytest.mark.parametrize("axes", list(AXES))
def test_rest_pose_faces_plus_x_left_plus_y_head_up(tmp_path, axes, rest):
  clip = human_bvh("cmu_daz", "cm", axes, rest)
  motion = _import(tmp_path, clip)
  rest_pos = {j: motion.rest_positions[motion.index(j)] for j in motion.joint_names}
  left = rest_pos["left_hip"] - rest_pos["right_hip"]
  np.testing.assert_allclose(left / np.linalg.norm(left), [0, 1, 0], atol=1e-9)
  up = rest_pos["head"] - rest_pos["pelvis"]
  np.testing.assert_allclose(up / np.linalg.norm(up), [0, 0, 1], atol=1e-9)
  forward = rest_pos["left_toe"] - rest_pos["left_ankle"]
  assert forward[0] > 0.1  # toes point +X
  # The whole rest pose is the canonical one (up to where the root is).
  expected = clip.rest_positions - clip.rest_positions[0]
  np.testing.assert_allclose(motion.rest_positions - rest_pos["pelvis"], expected, atol=1e-9)
  if rest == "A":
    arm = rest_pos["left_wrist"] - rest_pos["left_shoulder"]
    assert math.degrees(math.atan2(-arm[2], arm[1])) == pytest.approx(45.0)


# --- real CMU clips -----------------------------------------------------------------------------


def _pelvis_heights(readme: Path) -> dict[str, tuple[float, float]]:
  rows = {}
  for line in readme.read_text().splitlines():
    m = re.match(r"\| (\d\d_\d\d\.bvh) \|(?:[^|]*\|){4} ([\d.]+)-([\d.]+) /", line)
    if m:
      rows[m.group(1)] = (float(m.group(2)), float(m.group(3)))
  return rows


def test_real_cmu_clips_are_cmu_in_asf_units_y_up_with_documented_pelvis_heights():
  folder = shared_path("data", "mocap", "cmu_bvh")
  table = _pelvis_heights(folder.parent / "README.md")
  assert len(table) == 16
  for name, (low, high) in table.items():
    motion = load_human_motion(folder / name)
    assert motion.source["skeleton"] == "cmu", name
    assert motion.source["unit"] == "cmu_asf", name
    assert motion.source["up_axis"] == "+Y", name
    p2, p98 = np.percentile(motion.position("pelvis")[:, 2], [2, 98])
    assert p2 == pytest.approx(low, abs=0.03), name
    assert p98 == pytest.approx(high, abs=0.03), name


def test_real_cmu_rotations_carry_rest_bones():
  path = shared_path("data", "mocap", "cmu_bvh", "02_01.bvh")
  motion = load_human_motion(path)
  rot = _matrices(motion.rotations)
  for parent, child in (
    ("left_hip", "left_knee"),
    ("right_knee", "right_ankle"),
    ("left_shoulder", "left_elbow"),
    ("right_elbow", "right_wrist"),
  ):
    j, c = motion.index(parent), motion.index(child)
    bone = motion.rest_positions[c] - motion.rest_positions[j]
    np.testing.assert_allclose(
      np.einsum("tab,b->ta", rot[:, j], bone),
      motion.positions[:, c] - motion.positions[:, j],
      atol=1e-7,
    )


# --- unknown skeletons and mapping files --------------------------------------------------------


def _mapping_yaml(tmp_path: Path, data: object, name: str = "rig.yaml") -> Path:
  path = tmp_path / name
  path.write_text(yaml.safe_dump(data))
  return path


def test_unknown_skeleton_lists_its_joints_and_points_to_mapping(tmp_path):
  clip = human_bvh("custom", "cm", "y_up")
  path = clip.write(tmp_path / "rig.bvh")
  with pytest.raises(UnknownSkeletonError) as err:
    load_human_motion(path)
  message = str(err.value)
  assert str(path) in message
  assert "--mapping" in message
  for joint in ("bone_pelvis", "bone_left_wrist", "bone_right_ankle", "bone_left_thumb"):
    assert joint in message
  assert "_end" not in message  # End Sites are not joints to map
  for name in PRESET_NAMINGS:
    assert name in message


def test_mapping_file_imports_the_unknown_skeleton(tmp_path):
  clip = human_bvh("custom", "cm", "y_up", "A")
  path = clip.write(tmp_path / "rig.bvh")
  full = _mapping_yaml(tmp_path, {"name": "my_rig", "joints": clip.joint_of}, "full.yaml")
  motion = load_human_motion(path, load_mapping(full))
  assert motion.source["skeleton"] == "my_rig"
  assert motion.source["unit"] == "cm" and motion.source["up_axis"] == "+Y"
  assert motion.joint_names == CANONICAL_JOINTS
  np.testing.assert_allclose(motion.positions, clip.positions, atol=TOL_M, rtol=0)

  # Required joints only, unit from the file, no name: the file's stem names the mapping.
  joints = {j: clip.joint_of[j] for j in REQUIRED_JOINTS}
  minimal = _mapping_yaml(tmp_path, {"joints": joints, "unit_scale": 0.01}, "minimal.yaml")
  motion = load_human_motion(path, load_mapping(minimal))
  assert motion.source["skeleton"] == "minimal"
  assert motion.source["unit"] == "from mapping file"
  assert motion.source["unit_scale_m"] == pytest.approx(0.01)
  assert set(motion.joint_names) == set(REQUIRED_JOINTS)
  np.testing.assert_allclose(motion.positions, _truth(clip, motion), atol=TOL_M, rtol=0)


def test_mapping_naming_a_joint_the_file_lacks(tmp_path):
  clip = human_bvh("custom", "cm", "y_up")
  path = clip.write(tmp_path / "rig.bvh")
  mapping = _mapping_yaml(tmp_path, {"joints": {**clip.joint_of, "left_elbow": "no_such_joint"}})
  with pytest.raises(MotionFormatError, match=r"skeleton: .*finds no joint for \['left_elbow'\]"):
    load_human_motion(path, load_mapping(mapping))


_JOINTS = {j: f"bone_{j}" for j in REQUIRED_JOINTS}


@pytest.mark.parametrize(
  ("content", "words"),
  [
    ({"joints": {**_JOINTS, "left_tail": "bone_tail"}}, ("joints", "unknown", "left_tail")),
    (
      {"joints": {k: v for k, v in _JOINTS.items() if k != "left_elbow"}},
      ("joints", "required", "left_elbow"),
    ),
    ({"joints": _JOINTS, "unit_scale": -0.01}, ("unit_scale", "positive", "-0.01")),
    ({"joints": _JOINTS, "unit_scale": "cm"}, ("unit_scale", "positive", "'cm'")),
    ({"joints": list(_JOINTS)}, ("joints", "expected a mapping")),
    ("joints: [pelvis: {Hips\n  left: :\n", ("cannot read the mapping file",)),
  ],
  ids=["unknown_joint", "missing_required", "negative_scale", "scale_text", "joints_list", "yaml"],
)
def test_bad_mapping_files_name_the_field(tmp_path, content, words):
  path = tmp_path / "bad.yaml"
  path.write_text(content if isinstance(content, str) else yaml.safe_dump(content))
  with pytest.raises(MotionFormatError) as err:
    load_mapping(path)
  message = str(err.value)
  assert str(path) in message
  for word in words:
    assert word in message


def test_mapping_unit_scale_boolean_is_rejected(tmp_path):
  path = _mapping_yaml(tmp_path, {"joints": _JOINTS, "unit_scale": True})
  with pytest.raises(MotionFormatError, match="unit_scale"):
    load_mapping(path)


def test_missing_mapping_file(tmp_path):
  with pytest.raises(MotionFormatError, match="cannot read the mapping file"):
    load_mapping(tmp_path / "absent.yaml")


# --- malformed files ----------------------------------------------------------------------------


def _base() -> HumanBvh:
  return human_bvh("cmu", "cm", "y_up", frames=8)


def _motion_lines(text: str) -> tuple[list[str], int]:
  lines = text.split("\n")
  return lines, lines.index("MOTION") + 3  # first frame line


def _cut_mid_motion(text: str) -> str:
  lines, first = _motion_lines(text)
  half = lines[first + 4].split()
  return "\n".join([*lines[: first + 4], " ".join(half[: len(half) // 2])])


def _cut_mid_hierarchy(text: str) -> str:
  return text[: text.index("JOINT LeftForeArm")]


def _drop_one_value(text: str) -> str:
  lines, first = _motion_lines(text)
  lines[first + 2] = lines[first + 2].rsplit(" ", 1)[0]
  return "\n".join(lines)


def _nan(text: str) -> str:
  lines, first = _motion_lines(text)
  values = lines[first + 1].split()
  values[7] = "nan"
  lines[first + 1] = " ".join(values)
  return "\n".join(lines)


def _frames(count: int) -> Callable[[str], str]:
  def edit(text: str) -> str:
    lines, first = _motion_lines(text)
    lines[first - 2] = f"Frames: {count}"
    return "\n".join(lines[: first + count]) + "\n"

  return edit


def _channels() -> int:
  return sum(len(c) for c in _base().skeleton.channels)


@pytest.mark.parametrize(
  ("edit", "words"),
  [
    (
      _cut_mid_motion,
      ("MOTION has", f"values, expected Frames (8) x channels ({_channels()})"),
    ),
    (_cut_mid_hierarchy, ("expected 'JOINT', 'End' or '}'", "found 'end of file'")),
    (
      _drop_one_value,
      (f"MOTION has {8 * _channels() - 1} values", f"= {8 * _channels()}"),
    ),
    (_nan, ("expected a finite number", "nan")),
    (_frames(0), ("Frames: 0", "expected at least 2")),
    (_frames(1), ("Frames: 1", "expected at least 2")),
  ],
  ids=["cut_mid_motion", "cut_mid_hierarchy", "value_missing", "nan", "zero_frames", "one_frame"],
)
def test_malformed_bvh_names_the_file_and_the_expectation(tmp_path, edit, words):
  path = tmp_path / "broken.bvh"
  path.write_text(edit(_base().text()))
  with pytest.raises(MotionFormatError) as err:
    load_human_motion(path)
  message = str(err.value)
  assert str(path) in message
  for word in words:
    assert word in message


def test_joint_with_two_rotation_channels(tmp_path):
  clip = _base()
  joint = clip.skeleton.index("LeftForeArm")
  channels = list(clip.skeleton.channels)
  channels[joint] = ("Zrotation", "Xrotation")
  broken = replace(clip, skeleton=replace(clip.skeleton, channels=tuple(channels)))
  path = broken.write(tmp_path / "two.bvh")
  with pytest.raises(MotionFormatError) as err:
    load_human_motion(path)
  message = str(err.value)
  assert str(path) in message
  assert "'LeftForeArm'" in message and "ZX" in message and "all three of X, Y, Z" in message


def test_unsupported_suffix_and_missing_file(tmp_path):
  path = tmp_path / "clip.txt"
  path.write_text(_base().text())
  with pytest.raises(MotionFormatError, match=r"unsupported file type '\.txt'; expected \.bvh"):
    load_human_motion(path)
  with pytest.raises(MotionFormatError, match="cannot read the file") as err:
    load_human_motion(tmp_path / "absent.bvh")
  assert "absent.bvh" in str(err.value)


def test_crlf_file_reads_identically_to_lf(tmp_path):
  clip = human_bvh("mixamo", "cm", "y_up", "A")
  lf = clip.write(tmp_path / "lf.bvh")
  crlf = clip.write(tmp_path / "crlf.bvh", crlf=True)
  assert b"\r\n" in crlf.read_bytes() and b"\r" not in lf.read_bytes()
  a, b = load_human_motion(lf), load_human_motion(crlf)
  assert a.joint_names == b.joint_names
  for field in ("positions", "rotations", "rest_positions"):
    np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
  assert {k: v for k, v in a.source.items() if k not in ("path", "name")} == {
    k: v for k, v in b.source.items() if k not in ("path", "name")
  }


# --- resampling ---------------------------------------------------------------------------------

_OMEGA = math.radians(180.0)
"""Rotation rate about Z of the resampling test clip, rad/s."""


def _linear_clip(frames: int, fps: float = 120.0) -> tuple[HumanMotion, np.ndarray, np.ndarray]:
  rng = np.random.default_rng(3)
  start = rng.normal(size=(len(REQUIRED_JOINTS), 3))
  velocity = rng.normal(size=(len(REQUIRED_JOINTS), 3))
  time = np.arange(frames) / fps
  positions = start[None] + velocity[None] * time[:, None, None]
  half = 0.5 * _OMEGA * time
  quat = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], axis=-1)
  motion = HumanMotion(
    fps=fps,
    joint_names=REQUIRED_JOINTS,
    positions=positions,
    rotations=np.repeat(quat[:, None], len(REQUIRED_JOINTS), axis=1),
    rest_positions=start,
    source={"name": "line"},
  ).validate()
  return motion, start, velocity


def test_resample_linear_motion_and_constant_rate_rotation():
  motion, start, velocity = _linear_clip(121)
  assert motion.duration == pytest.approx(1.0)
  out = motion.resample(50.0)
  assert out.fps == 50.0 and out.num_frames == 51
  assert out.duration == pytest.approx(1.0)
  assert out.source["resampled_from_fps"] == 120.0
  time = np.arange(51) / 50.0
  np.testing.assert_allclose(
    out.positions, start[None] + velocity[None] * time[:, None, None], atol=1e-12
  )
  got = Rotation.from_quat(out.rotations[:, 0][:, [1, 2, 3, 0]])
  expected = Rotation.from_rotvec(np.outer(_OMEGA * time, [0, 0, 1]))
  assert np.max((expected.inv() * got).magnitude()) < 1e-9
  # t = 0.01 s lies between the 120 fps frames 1 and 2: slerp gives 1.8 degrees about Z.
  at_100 = motion.resample(100.0)
  q = at_100.rotations[1, 3]
  a = math.radians(1.8) / 2
  np.testing.assert_allclose(q * np.sign(q[0]), [math.cos(a), 0, 0, math.sin(a)], atol=1e-12)
  np.testing.assert_allclose(np.linalg.norm(out.rotations, axis=-1), 1.0, atol=1e-12)


@pytest.mark.parametrize(("frames", "fps"), [(100, 30.0), (121, 24.0), (37, 240.0), (50, 119.0)])
def test_resample_keeps_the_time_span(frames, fps):
  motion, _, _ = _linear_clip(frames)
  out = motion.resample(fps)
  assert out.duration <= motion.duration + 1e-12
  assert out.duration > motion.duration - 1.0 / fps
  np.testing.assert_allclose(out.positions[0], motion.positions[0], atol=1e-12)
  out.validate()


def test_resample_rejects_non_positive_fps():
  motion, _, _ = _linear_clip(10)
  with pytest.raises(ValueError, match="fps must be positive"):
    motion.resample(0.0)


# --- unit detection -----------------------------------------------------------------------------


@pytest.mark.parametrize(
  ("leg", "unit", "name"),
  [
    (82.0, 0.01, "cm"),
    (0.82, 1.0, "m"),
    (820.0, 0.001, "mm"),
    (32.3, 0.0254, "inch"),
    (14.9, 0.0254 / 0.45, "cmu_asf"),
    (2.7, 0.3048, "foot"),
    (8.2, 0.1, "estimated from leg length"),
  ],
)
def test_detect_unit_scale(leg, unit, name):
  scale, got = detect_unit_scale(leg)
  assert got == name
  assert scale == pytest.approx(unit, rel=1e-9)


@pytest.mark.parametrize("leg", [0.0, -82.0, float("nan")])
def test_detect_unit_scale_rejects_non_positive(leg):
  with pytest.raises(ValueError, match="leg length must be positive"):
    detect_unit_scale(leg)


def test_odd_unit_is_estimated_on_import(tmp_path):
  clip = human_bvh("lafan1", "dm", "y_up")
  motion = _import(tmp_path, clip)
  assert motion.source["unit"] == "estimated from leg length"
  assert motion.source["unit_scale_m"] == pytest.approx(0.82 / (LEG_LENGTH_M / 0.1))


def test_smpl_named_bvh_files_are_recognised(tmp_path):
  """AMASS-derived BVH files: SMPL's joints under short names (root, lhip, ..., rwrist) or under
  SMPL's own (Pelvis, L_Hip, ..., R_Wrist)."""
  clip = human_bvh("smpl", "cm", "y_up", frames=8)
  short = load_human_motion(clip.write(tmp_path / "short.bvh"))
  assert short.source["skeleton"] == "smpl" and short.joint_names == CANONICAL_JOINTS
  full_names = {"root": "Pelvis", "spine1": "Spine1", "spine2": "Spine2", "spine3": "Spine3"}
  full_names |= {"neck": "Neck", "head": "Head"}
  for tok, side in (("l", "L_"), ("r", "R_")):
    for part in ("hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist", "hand"):
      full_names[f"{tok}{part}"] = f"{side}{part.capitalize()}"
  text = re.sub(
    r"^(\s*(?:ROOT|JOINT) )(\w+)$",
    lambda m: m.group(1) + full_names[m.group(2)],
    clip.text(),
    flags=re.MULTILINE,
  )
  (tmp_path / "full.bvh").write_text(text)
  full = load_human_motion(tmp_path / "full.bvh")
  assert full.source["skeleton"] == "smpl_full" and full.joint_names == CANONICAL_JOINTS
  np.testing.assert_allclose(full.positions, short.positions, atol=1e-9)
  np.testing.assert_allclose(short.positions, _truth(clip, short), atol=TOL_M)
