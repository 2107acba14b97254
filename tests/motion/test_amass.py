"""AMASS reading: approximate skeleton, smplx on synthetic body-model files, malformed inputs."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cwi.motion.amass import APPROX_REST_JOINTS, TEMPLATE_TO_CANONICAL, read_amass
from cwi.motion.human import MotionFormatError

C = TEMPLATE_TO_CANONICAL
UPRIGHT = Rotation.from_euler("x", 90, degrees=True).as_rotvec()
"""AMASS's usual root orientation of a standing subject: template Y up -> world Z up."""
TOP_DOWN = ("head", "neck", "chest", "spine", "pelvis", "left_hip", "left_knee", "left_ankle")
CANONICAL_FACING = Rotation.from_matrix(C).as_rotvec()
"""Root orientation that makes the subject face +X with its left at +Y."""

# Synthetic body model, template frame (X left, Y up, Z forward); body joints in SMPL order.
BODY = np.array(
  [
    (0.0, 0.0, 0.0),  # pelvis
    (0.1, -0.1, 0.0),  # left hip
    (-0.1, -0.1, 0.0),
    (0.0, 0.1, 0.0),  # spine1
    (0.1, -0.5, 0.0),  # left knee
    (-0.1, -0.5, 0.0),
    (0.0, 0.2, 0.0),  # spine2
    (0.1, -0.9, 0.0),  # left ankle
    (-0.1, -0.9, 0.0),
    (0.0, 0.3, 0.0),  # spine3
    (0.1, -0.95, 0.1),  # left foot
    (-0.1, -0.95, 0.1),
    (0.0, 0.5, 0.0),  # neck
    (0.05, 0.45, 0.0),  # left collar
    (-0.05, 0.45, 0.0),
    (0.0, 0.6, 0.0),  # head
    (0.2, 0.45, 0.0),  # left shoulder
    (-0.2, 0.45, 0.0),
    (0.5, 0.45, 0.0),  # left elbow
    (-0.5, 0.45, 0.0),
    (0.75, 0.45, 0.0),  # left wrist
    (-0.75, 0.45, 0.0),
  ]
)
BODY_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
FINGERS = ("index", "middle", "pinky", "ring", "thumb")  # SMPL-H / SMPL-X hand joint order
MIDDLE1_REACH = 0.1
"""The middle-finger base (the reader's hand point) is this far beyond the wrist along the arm."""
NUM_VERTICES = {"smplh": 6890, "smplx": 10475}  # smplx picks extra points by fixed vertex ids
ELBOW, LEFT_ELBOW_POSE = 18, slice(54, 57)

CANONICAL_TO_SMPL = {
  "pelvis": 0,
  "left_hip": 1,
  "right_hip": 2,
  "spine": 3,
  "left_knee": 4,
  "right_knee": 5,
  "left_ankle": 7,
  "right_ankle": 8,
  "chest": 9,
  "left_toe": 10,
  "right_toe": 11,
  "neck": 12,
  "left_collar": 13,
  "right_collar": 14,
  "head": 15,
  "left_shoulder": 16,
  "right_shoulder": 17,
  "left_elbow": 18,
  "right_elbow": 19,
  "left_wrist": 20,
  "right_wrist": 21,
}


def _model_index(model_type: str, canonical: str) -> int:
  """Model joint behind a canonical joint; the hand point is the middle-finger base (middle1)."""
  first_hand = 22 if model_type == "smplh" else 25  # SMPL-X has jaw and eyes before the hands
  middle1 = {"left_hand": first_hand + 3, "right_hand": first_hand + 15 + 3}
  return middle1[canonical] if canonical in middle1 else CANONICAL_TO_SMPL[canonical]


def _model_joints(model_type: str) -> tuple[np.ndarray, list[int]]:
  """All model joints and parents: body, (SMPL-X: jaw and eyes), then 15 per hand, fingers along
  the arm so the middle-finger base is MIDDLE1_REACH beyond the wrist."""
  joints, parents = [*BODY], [*BODY_PARENTS]
  if model_type == "smplx":
    joints += [
      BODY[15] + (0, 0.05, 0.05),
      BODY[15] + (0.03, 0.1, 0.08),
      BODY[15] + (-0.03, 0.1, 0.08),
    ]
    parents += [15, 15, 15]
  for wrist, sign in ((20, 1.0), (21, -1.0)):
    for f, _ in enumerate(FINGERS):
      for k in range(3):
        parents.append(wrist if k == 0 else len(joints) - 1)
        reach = MIDDLE1_REACH if k == 0 else MIDDLE1_REACH + 0.03 * k
        joints.append(BODY[wrist] + (sign * reach, 0.0, 0.02 * (f - 1)))
  return np.array(joints), parents


def _write_model(path: Path, model_type: str) -> Path:
  """A body-model npz in the format smplx reads, one vertex per joint (skinned to it alone) and the
  rest of the mesh at the pelvis, so that the joints are known by construction."""
  joints, parents = _model_joints(model_type)
  j, v = len(joints), NUM_VERTICES[model_type]
  vertices = np.zeros((v, 3))
  vertices[:j] = joints
  weights = np.zeros((v, j))
  weights[np.arange(j), np.arange(j)] = 1.0
  weights[j:, 0] = 1.0
  # Column 0 stretches heights by 5 % per unit, column 12 widths by 10 %. SMPL-H files (AMASS's)
  # hold 16 shape components; a 20-column SMPL-X file holds 10 shape and 10 expression ones, so its
  # column 12 is an expression, which the reader leaves at zero.
  shapedirs = np.zeros((v, 3, 16 if model_type == "smplh" else 20), dtype=np.float32)
  shapedirs[:, 1, 0] = 0.05 * vertices[:, 1]
  shapedirs[:, 0, 12] = 0.1 * vertices[:, 0]
  arrays = {
    "v_template": vertices,
    "shapedirs": shapedirs,
    "posedirs": np.zeros((v, 3, 9 * (j - 1)), dtype=np.float32),
    "J_regressor": np.eye(j, v),
    "weights": weights,
    "kintree_table": np.array([parents, list(range(j))]),
    "f": np.array([[0, 1, 2]]),
    "hands_componentsl": np.eye(45),
    "hands_componentsr": np.eye(45),
    "hands_meanl": np.full(45, 0.3),
    "hands_meanr": np.full(45, -0.3),
  }
  if model_type == "smplx":
    arrays |= {"lmk_faces_idx": np.array([0]), "lmk_bary_coords": np.array([[1.0, 0.0, 0.0]])}
  path.parent.mkdir(parents=True, exist_ok=True)
  np.savez_compressed(path, **arrays)
  return path


def _write_clip(path: Path, poses, **fields) -> Path:
  """An AMASS-like clip; a field given as None is left out."""
  poses = np.asarray(poses, dtype=float)
  defaults = {
    "poses": poses,
    "trans": np.zeros((len(poses), 3)),
    "betas": np.zeros(16),
    "gender": np.array("male"),
    "mocap_framerate": np.array(120.0),
  }
  np.savez(path, **{k: a for k, a in (defaults | fields).items() if a is not None})
  return path


def _poses(frames: int, width: int = 156, root=(0.0, 0.0, 0.0)) -> np.ndarray:
  poses = np.zeros((frames, width))
  poses[:, :3] = root
  return poses


def _random_poses(frames: int, width: int, seed: int) -> np.ndarray:
  return np.random.default_rng(seed).normal(scale=0.6, size=(frames, width))


def _matrices(wxyz: np.ndarray) -> np.ndarray:
  return (
    Rotation.from_quat(wxyz.reshape(-1, 4)[:, [1, 2, 3, 0]])
    .as_matrix()
    .reshape(*wxyz.shape[:-1], 3, 3)
  )


def _assert_bones_follow_rotations(motion) -> None:
  """The defining property: each parent's rotation carries its rest bone onto the posed bone.

  spine -> chest spans SMPL's spine2, which has no canonical joint: when spine2 bends, that bone
  shortens a little, which no rotation can reproduce, so only its direction is checked."""
  rot = _matrices(motion.rotations)
  for j, p in enumerate(motion.parents):
    if p < 0:
      continue
    carried = np.einsum("tab,b->ta", rot[:, p], motion.rest_positions[j] - motion.rest_positions[p])
    posed = motion.positions[:, j] - motion.positions[:, p]
    if motion.joint_names[j] == "chest":
      carried = carried / np.linalg.norm(carried, axis=-1, keepdims=True)
      posed = posed / np.linalg.norm(posed, axis=-1, keepdims=True)
    np.testing.assert_allclose(carried, posed, atol=2e-5, err_msg=motion.joint_names[j])


# --- approximate skeleton ----------------------------------------------------------------------


def test_approximate_zero_pose_stands_upright_about_1_7_m(tmp_path):
  trans = np.tile([0.5, -1.0, 0.9], (2, 1))
  motion = read_amass(_write_clip(tmp_path / "stand.npz", _poses(2, root=UPRIGHT), trans=trans))
  z = {name: motion.position(name)[:, 2] for name in motion.joint_names}
  for upper, lower in itertools.pairwise(TOP_DOWN):
    assert np.all(z[upper] > z[lower] + 0.02), (upper, lower)
  # The head joint sits about 0.17 m below the crown, the ankle about 0.08 m above the soles.
  stature = z["head"][0] - z["left_ankle"][0] + 0.17 + 0.08
  assert 1.6 < stature < 1.8
  # Rx(+90 deg) faces -Y with the left side at +X, as AMASS's standing subjects do.
  assert np.all(motion.position("left_shoulder")[:, 0] > motion.position("right_shoulder")[:, 0])
  # The root rotates about itself: the pelvis is at trans + the template's pelvis.
  np.testing.assert_allclose(motion.position("pelvis"), trans + APPROX_REST_JOINTS[0])
  assert motion.source["body_model"] == "approximate" and motion.source["model_type"] == "smplh"
  assert motion.source["name"] == "stand" and motion.source["format"] == "amass"
  assert motion.fps == 120.0 and motion.source["source_fps"] == 120.0


def test_approximate_canonical_facing_has_left_at_plus_y_and_identity_rotations(tmp_path):
  motion = read_amass(_write_clip(tmp_path / "c.npz", _poses(3, root=CANONICAL_FACING)))
  pelvis = motion.position("pelvis")
  for side, sign in (("left", 1), ("right", -1)):
    for part in ("hip", "shoulder", "wrist", "hand"):
      offset = motion.position(f"{side}_{part}") - pelvis
      assert np.all(sign * offset[:, 1] > 0.05), (side, part)
  assert np.all(motion.position("left_toe")[:, 0] > motion.position("left_ankle")[:, 0])  # +X front
  np.testing.assert_allclose(np.abs(motion.rotations[..., 0]), 1.0, atol=1e-12)
  # Positions are then the rest pose, moved: same axes, same geometry.
  np.testing.assert_allclose(
    motion.positions[0] - pelvis[0], motion.rest_positions - motion.rest_positions[0], atol=1e-12
  )
  assert motion.joint_names[int(np.argmax(motion.rest_positions[:, 2]))] == "head"


@pytest.mark.parametrize("width", [156, 165])
def test_approximate_bones_follow_rotations_for_a_random_pose(tmp_path, width):
  poses = _random_poses(6, width, seed=width)
  trans = np.random.default_rng(1).normal(size=(6, 3))
  motion = read_amass(_write_clip(tmp_path / "r.npz", poses, trans=trans))
  assert motion.source["model_type"] == ("smplh" if width == 156 else "smplx")
  _assert_bones_follow_rotations(motion)
  assert np.all(np.isfinite(motion.positions)) and np.all(np.isfinite(motion.rotations))


def test_rest_frame_with_zero_orientation_has_rotations_c_transpose(tmp_path):
  motion = read_amass(_write_clip(tmp_path / "zero.npz", _poses(2)))
  expected = np.broadcast_to(C.T, (2, len(motion.joint_names), 3, 3))
  np.testing.assert_allclose(_matrices(motion.rotations), expected, atol=1e-12)
  # Zero orientation leaves the template (Y up) lying in the Z-up world: head towards +Y.
  assert np.all(motion.position("head")[:, 1] > motion.position("pelvis")[:, 1] + 0.4)


# --- smplx on synthetic body-model files -------------------------------------------------------


def _expected_rest(model_type: str, betas: np.ndarray) -> np.ndarray:
  """Template rest joints of the synthetic model for these betas (see `_write_model`)."""
  rest, _ = _model_joints(model_type)
  rest[:, 1] *= 1 + 0.05 * betas[0]
  if model_type == "smplh":
    rest[:, 0] *= 1 + 0.1 * betas[12]
  return rest


def test_smplh_elbow_bend_matches_hand_computation(tmp_path):
  _write_model(tmp_path / "models" / "smplh" / "SMPLH_MALE.npz", "smplh")
  betas = np.zeros(16)
  betas[0], betas[12] = 1.0, 1.0
  poses = _poses(2)
  poses[1, LEFT_ELBOW_POSE] = (0.0, -math.pi / 2, 0.0)  # about template up: forearm to the front
  poses[:, 66:] = _random_poses(2, 90, seed=3)  # finger poses move neither wrist nor middle base
  trans = np.tile([1.0, 2.0, 3.0], (2, 1))
  clip = _write_clip(tmp_path / "bend.npz", poses, trans=trans, betas=betas)
  motion = read_amass(clip, body_models=tmp_path / "models")

  rest = _expected_rest("smplh", betas)
  elbow, wrist = rest[ELBOW], rest[20]
  hand = wrist + np.array([MIDDLE1_REACH * 1.1, 0.0, 0.0])  # beta 12 widens by 10 %
  right_hand = rest[21] - np.array([MIDDLE1_REACH * 1.1, 0.0, 0.0])
  np.testing.assert_allclose(motion.position("left_wrist")[0], trans[0] + wrist, atol=1e-5)
  forearm, reach = wrist[0] - elbow[0], hand[0] - elbow[0]
  np.testing.assert_allclose(
    motion.position("left_wrist")[1], trans[1] + elbow + (0, 0, forearm), atol=1e-5
  )
  np.testing.assert_allclose(
    motion.position("left_hand")[1], trans[1] + elbow + (0, 0, reach), atol=1e-5
  )
  np.testing.assert_allclose(motion.position("right_hand")[1], trans[1] + right_hand, atol=1e-5)
  # Rest pose: the template joints (with all 16 betas) in canonical axes.
  expected_rest = [rest[_model_index("smplh", name)] for name in motion.joint_names]
  np.testing.assert_allclose(motion.rest_positions, np.array(expected_rest) @ C.T, atol=1e-6)
  # Frame 0 (zero pose and orientation): every rotation is C.T; frame 1: the bent arm's is Ry C.T.
  rot = _matrices(motion.rotations)
  np.testing.assert_allclose(rot[0], np.broadcast_to(C.T, (23, 3, 3)), atol=1e-9)
  bend = Rotation.from_euler("y", -90, degrees=True).as_matrix()
  for name in ("left_elbow", "left_wrist", "left_hand"):
    np.testing.assert_allclose(rot[1, motion.index(name)], bend @ C.T, atol=1e-9)
  assert motion.source["body_model"] == str(tmp_path / "models" / "smplh" / "SMPLH_MALE.npz")
  assert motion.source["num_betas"] == 16 and motion.source["gender"] == "male"


def test_smplh_bones_follow_rotations_for_a_random_pose_amass_layout(tmp_path):
  _write_model(tmp_path / "smplh" / "female" / "model.npz", "smplh")
  betas = np.random.default_rng(2).normal(size=16)
  trans = np.random.default_rng(4).normal(size=(200, 3))
  poses = _random_poses(200, 156, seed=5)  # more than one smplx chunk
  clip = _write_clip(
    tmp_path / "r.npz", poses, trans=trans, betas=betas, gender=np.array(b"female")
  )
  motion = read_amass(clip, body_models=tmp_path)
  _assert_bones_follow_rotations(motion)
  assert motion.source["gender"] == "female"
  assert motion.source["body_model"] == str(tmp_path / "smplh" / "female" / "model.npz")


def test_smplx_model_in_a_flat_folder_and_frame_rate_alias(tmp_path):
  _write_model(tmp_path / "models" / "SMPLX_NEUTRAL.npz", "smplx")
  poses = _random_poses(4, 165, seed=6)
  poses[0] = 0.0
  poses[0, LEFT_ELBOW_POSE] = (0.0, -math.pi / 2, 0.0)
  betas = np.zeros(16)
  betas[0] = -1.0  # 5 % shorter
  betas[12] = 5.0  # past the file's 10 shape components: not used
  clip = _write_clip(
    tmp_path / "x.npz",
    poses,
    betas=betas,
    gender=np.array("neutral"),
    mocap_framerate=None,
    mocap_frame_rate=np.array(60.0),
  )
  motion = read_amass(clip, body_models=tmp_path / "models")
  assert motion.fps == 60.0 and motion.source["model_type"] == "smplx"
  assert motion.source["num_betas"] == 10
  rest = _expected_rest("smplx", betas)
  expected_rest = [rest[_model_index("smplx", name)] for name in motion.joint_names]
  np.testing.assert_allclose(motion.rest_positions, np.array(expected_rest) @ C.T, atol=1e-6)
  elbow = rest[ELBOW]
  for name in ("left_wrist", "left_hand"):
    reach = rest[_model_index("smplx", name)][0] - elbow[0]
    expected = elbow + np.array([0.0, 0.0, reach])  # the forearm turned to the front
    np.testing.assert_allclose(motion.position(name)[0], expected, atol=1e-5)
  _assert_bones_follow_rotations(motion)


def test_missing_body_model_names_the_paths_looked_for(tmp_path):
  _write_model(tmp_path / "smplh" / "SMPLH_MALE.npz", "smplh")
  clip = _write_clip(tmp_path / "f.npz", _poses(2), gender=np.array("female"))
  with pytest.raises(MotionFormatError, match="gender: no SMPLH body model for 'female'") as err:
    read_amass(clip, body_models=tmp_path)
  assert str(tmp_path / "smplh" / "SMPLH_FEMALE.npz") in str(err.value)


def test_body_models_need_the_gender(tmp_path):
  clip = _write_clip(tmp_path / "c.npz", _poses(2), gender=None)
  assert read_amass(clip).source["gender"] == "unknown"  # the approximate skeleton does without
  with pytest.raises(MotionFormatError, match="gender: missing"):
    read_amass(clip, body_models=tmp_path)


def test_broken_body_model_file_is_a_clear_error(tmp_path):
  model = tmp_path / "SMPLH_MALE.npz"
  np.savez(model, v_template=np.zeros((3, 3)))
  with pytest.raises(MotionFormatError, match="cannot load it as a smplh body model"):
    read_amass(_write_clip(tmp_path / "c.npz", _poses(2)), body_models=tmp_path)


# --- malformed clips ---------------------------------------------------------------------------


def _truncated(path: Path) -> Path:
  _write_clip(path, _poses(10))
  data = path.read_bytes()
  path.write_bytes(data[: len(data) // 2])
  return path


def _npy_file(path: Path) -> Path:
  with path.open("wb") as f:  # np.save(path) would append .npy to the name
    np.save(f, np.zeros(3))
  return path


@pytest.mark.parametrize(
  ("make", "message"),
  [
    (_truncated, r"cannot read it as an npz archive"),
    (lambda p: _write_clip(p, _poses(3, width=150)), r"poses: shape \(3, 150\), expected"),
    (lambda p: _write_clip(p, _poses(0)), r"poses: 0 frames"),
    (lambda p: _write_clip(p, _poses(1)), r"poses: 1 frames, expected at least 2"),
    (
      lambda p: _write_clip(p, _poses(3), trans=np.array([[0, 0, np.nan]] * 3)),
      r"trans: contains NaN",
    ),
    (lambda p: _write_clip(p, _poses(3), trans=np.zeros((2, 3))), r"trans: shape \(2, 3\)"),
    (lambda p: _write_clip(p, _poses(3), trans=None), r"trans: missing"),
    (
      lambda p: _write_clip(p, np.where(np.eye(3, 156) > 0, np.inf, 0.0)),
      r"poses: contains NaN or infinite",
    ),
    (lambda p: _write_clip(p, _poses(3), mocap_framerate=None), r"mocap_framerate: missing"),
    (lambda p: _write_clip(p, _poses(3), mocap_framerate=np.array(0.0)), r"mocap_framerate: 0.0"),
    (
      lambda p: _write_clip(p, _poses(3), mocap_framerate=np.array(1e9)),
      r"mocap_framerate: 1e\+09, expected 1 to 2000 frames per second",
    ),
    (
      lambda p: _write_clip(p, _poses(3), mocap_framerate=np.array(0.01)),
      r"mocap_framerate: 0.01, expected 1 to 2000",
    ),
    (
      lambda p: _write_clip(p, _poses(3), trans=np.full((3, 3), 1e200)),
      r"trans: values up to 1e\+200 m, expected within 100000 m",
    ),
    (lambda p: _write_clip(p, _poses(3), gender=np.array("robot")), r"gender: 'robot', expected"),
    (lambda p: _write_clip(p, _poses(3), betas=np.zeros(0)), r"betas: shape \(0,\)"),
    (
      lambda p: np.savez(p, betas=np.zeros(16), gender=np.array("male")) or p,
      r"poses: missing; expected an AMASS motion file",
    ),
    (_npy_file, r"a single .npy array"),
    (lambda p: p.write_text("not an archive") or p, r"cannot read it as an npz archive"),
    (lambda p: p, r"file not found"),
  ],
)
def test_malformed_clips_name_file_and_field(tmp_path, make, message):
  path = tmp_path / "clip.npz"
  make(path)
  with pytest.raises(MotionFormatError, match=message) as err:
    read_amass(path)
  assert str(path) in str(err.value)
