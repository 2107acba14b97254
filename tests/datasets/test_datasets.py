"""M_u / M_l libraries, manifests, proposals, report and `cwi dataset`, on synthetic clips."""

from __future__ import annotations

import json
import re
import shutil
import warnings
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from cwi.cli import main
from cwi.datasets import (
  ClipError,
  build_dataset,
  find_clips,
  load_clip,
)
from cwi.datasets.clips import BaseMotion
from cwi.datasets.lower import (
  UPRIGHT_ROT6D,
  LowerBodyLibrary,
  LowerLayout,
  ManifestError,
  lower_features,
  plan_lower_library,
  propose_candidates,
  read_manifest,
  window_candidates,
)
from cwi.datasets.upper import (
  PAPER_FRAMES,
  SIZE_BUDGET_BYTES,
  UpperBodyLibrary,
  UpperLayout,
  split_of,
  to_storage,
  upper_features,
)
from cwi.features import LOWER_STATE_FEATURES, RESET_FEATURES
from cwi.geometry import rot6d, rot_z, wxyz_to_matrix
from cwi.motion import synthetic
from cwi.retarget.clip import RobotClip, load_clip_arrays
from cwi.retarget.pipeline import RetargetPipeline
from cwi.robots import get_robot

SPEC = get_robot("oli")


def _eval_name(prefix: str) -> str:
  """A clip name that the hash split puts in eval, so both splits are non-empty in the tests."""
  return next(f"{prefix}_{k}" for k in range(1000) if split_of(f"{prefix}_{k}") == "eval")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
  """Four retargeted synthetic clips (walk, turning walk, squat, gestures), one corrupt file and
  one clip relabelled as made for G1; plus walk and squat manifests."""
  root = tmp_path_factory.mktemp("datasets")
  clips = root / "clips"
  pipeline = RetargetPipeline("oli")
  upper_name = _eval_name("gestures")
  motions = {
    "walk_straight": synthetic.walk(2.0, 0.8, 0.0, None, 1),
    "walk_turn": synthetic.walk(2.0, 0.6, 0.4, None, 2),
    "squat_deep": synthetic.squat(2.5, 0.35, 2.5, 3),
    upper_name: synthetic.upper_body(2.0, 4),
  }
  for name, motion in motions.items():
    pipeline.retarget(motion).save(clips / f"{name}.npz")
  (clips / "broken.npz").write_bytes(b"not an npz at all")
  with np.load(clips / "walk_turn.npz") as data:
    arrays = {k: data[k] for k in data.files}
  meta = json.loads(str(arrays["meta"]))
  arrays["meta"] = np.array(json.dumps({**meta, "robot": "g1"}))
  np.savez(clips / "other_robot.npz", **arrays)
  walk = root / "walk.yaml"
  walk.write_text("kind: walk\nclips:\n  - {name: walk_straight, start_s: 0.5, end_s: 1.5}\n")
  squat = root / "squat.yaml"
  squat.write_text("clips:\n  - name: squat_deep\n")
  return {"root": root, "clips": clips, "walk": walk, "squat": squat, "upper_name": upper_name}


@pytest.fixture(scope="module")
def built(corpus):
  out = corpus["root"] / "dataset"
  result = build_dataset(
    corpus["clips"], "oli", out, corpus["walk"], corpus["squat"], log=lambda _: None
  )
  return out, result


def _clip(corpus, name: str) -> RobotClip:
  layout = UpperLayout.from_spec(SPEC)
  return load_clip(
    next(c for c in find_clips(corpus["clips"]) if c.name == name),
    "oli",
    layout.joints + SPEC.lower_joints,
    layout.bodies,
  )


def test_bad_clip_files_are_skipped_and_named(built, corpus) -> None:
  out, result = built
  reasons = dict(result.failures)
  assert set(reasons) == {
    str(corpus["clips"] / "broken.npz"),
    str(corpus["clips"] / "other_robot.npz"),
  }
  assert "not a readable npz" in reasons[str(corpus["clips"] / "broken.npz")]
  assert "for robot 'g1', expected 'oli'" in reasons[str(corpus["clips"] / "other_robot.npz")]
  library = UpperBodyLibrary(out / "upper", split="all")
  assert library.num_clips == 4
  assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temp folders left


def test_one_clip_type_built_and_loaded(corpus, tmp_path) -> None:
  """The retargeter's RobotClip and the loaded one are one type: loaded, it holds the file's arrays
  (float64, the stored velocities, name and path); saved again, it writes the same file."""
  path = corpus["clips"] / "walk_turn.npz"
  built = RetargetPipeline("oli").retarget(synthetic.walk(2.0, 0.6, 0.4, None, 2))
  loaded = RobotClip.load(path)
  assert loaded.name == "walk_turn" and loaded.path == path
  assert loaded.joint_pos.dtype == np.float64 and loaded.body_rot_w.shape[-2:] == (3, 3)
  assert loaded.stored_joint_vel is not None and built.stored_joint_vel is None
  with np.load(path) as data:
    stored = {k: data[k] for k in data.files}
  for key in ("joint_vel", "body_lin_vel_w", "body_ang_vel_w"):
    np.testing.assert_array_equal(getattr(loaded, key), stored[key].astype(np.float64))
    np.testing.assert_allclose(getattr(built, key), stored[key], atol=1e-4, err_msg=key)
  again = RobotClip.load(loaded.save(tmp_path / "again.npz")).arrays()
  for key, array in loaded.arrays().items():
    if key == "body_quat_w":  # matrix -> wxyz again: float32 rounding
      np.testing.assert_allclose(again[key], array, atol=1e-6)
    else:
      np.testing.assert_array_equal(again[key], array, err_msg=key)
  from_datasets = _clip(corpus, "walk_turn")
  assert type(from_datasets) is RobotClip and from_datasets.name == "walk_turn"
  assert from_datasets.quality == loaded.quality and from_datasets.meta == loaded.meta


def test_a_clip_file_without_our_keys_is_a_clip_error(corpus, tmp_path) -> None:
  with np.load(corpus["clips"] / "walk_turn.npz") as data:
    arrays = {k: data[k] for k in data.files if k != "contact"}
  np.savez(tmp_path / "no_contact.npz", **arrays)
  clip = next(c for c in find_clips(tmp_path) if c.name == "no_contact")
  with pytest.raises(ClipError, match=r"no_contact\.npz: contact: missing"):
    load_clip(clip, "oli", (), ())


def _mujoco_pose(model: mujoco.MjModel, arrays: dict, t: int) -> mujoco.MjData:
  """MuJoCo's own forward kinematics of frame t of a clip (qpos = root pose + joint angles)."""
  data = mujoco.MjData(model)
  base = list(arrays["body_names"]).index(SPEC.base_body)
  data.qpos[:3] = arrays["body_pos_w"][t, base]
  data.qpos[3:7] = arrays["body_quat_w"][t, base]
  for j, joint in enumerate(arrays["joint_names"]):
    data.qpos[model.joint(str(joint)).qposadr[0]] = arrays["joint_pos"][t, j]
  mujoco.mj_kinematics(model, data)
  return data


def _hand_keypoints_by_hand(data: mujoco.MjData) -> np.ndarray:
  """base_rot^T (site_pos + site_rot @ offset - base_pos) for both hands and all three points."""
  base_pos = data.body(SPEC.base_body).xpos
  base_rot = data.body(SPEC.base_body).xmat.reshape(3, 3)
  points = np.zeros((2, 3, 3))
  for h, hand in enumerate(SPEC.hand_frames):
    site = data.site(hand.site)
    for p, offset in enumerate(hand.keypoint_offsets):
      world = site.xpos + site.xmat.reshape(3, 3) @ np.asarray(offset)
      points[h, p] = base_rot.T @ (world - base_pos)
  return points


def test_base_frame_features_match_mujoco_kinematics(built, corpus) -> None:
  """One frame by hand, from MuJoCo's kinematics of the clip's qpos, against the stored frame."""
  out, _ = built
  name, t = corpus["upper_name"], 80
  arrays = load_clip_arrays(corpus["clips"] / f"{name}.npz")
  data = _mujoco_pose(SPEC.compile_raw_model(), arrays, t)
  base_pos = data.body(SPEC.base_body).xpos
  base_rot = data.body(SPEC.base_body).xmat.reshape(3, 3)

  frame = UpperBodyLibrary(out / "upper", split="all").clip(name)
  got = {k: np.asarray(v[t], dtype=np.float64) for k, v in frame.items()}
  error = np.linalg.norm(got["hand_keypoints"] - _hand_keypoints_by_hand(data), axis=-1)
  assert error.max() < 1e-3
  for k, role in enumerate(UpperLayout.from_spec(SPEC).key_roles):
    body = data.body(SPEC.upper_key_bodies[role])
    rot = base_rot.T @ body.xmat.reshape(3, 3)
    assert np.linalg.norm(got["body_pos"][k] - base_rot.T @ (body.xpos - base_pos)) < 1e-3
    assert np.abs(got["body_rot6d"][k] - np.concatenate([rot[:, 0], rot[:, 1]])).max() < 1e-3
    corner = base_rot.T @ (body.xpos + body.xmat.reshape(3, 3) @ np.array([0.1, 0, 0]) - base_pos)
    assert np.linalg.norm(got["body_keypoints"][k, 0] - corner) < 1e-3
  q = [data.qpos[model_adr] for model_adr in _qpos_addresses(SPEC.upper_joints)]
  assert np.abs(got["joint_pos"] - q).max() < 1e-3
  q_lower = [data.qpos[model_adr] for model_adr in _qpos_addresses(SPEC.lower_joints)]
  assert np.abs(got["lower_joint_pos"] - q_lower).max() < 1e-3


def _qpos_addresses(joints) -> list[int]:
  model = SPEC.compile_raw_model()
  return [int(model.joint(j).qposadr[0]) for j in joints]


def test_hand_site_offset_and_rotation_are_applied(corpus) -> None:
  """Oli's hand sites sit at their bodies' origins; move and turn them to test the composition."""

  def moved_spec_fn():
    spec = SPEC.spec_fn()
    for side, sign in (("left", 1.0), ("right", -1.0)):
      site = spec.site(f"{side}_hand_frame")
      site.pos = [0.05, sign * 0.02, -0.03]
      site.quat = [np.cos(0.4), 0.0, np.sin(0.4), 0.0]  # 0.8 rad about y
    return spec

  moved = replace(SPEC, spec_fn=moved_spec_fn)
  name, t = corpus["upper_name"], 80
  arrays = load_clip_arrays(corpus["clips"] / f"{name}.npz")
  data = _mujoco_pose(moved.compile_raw_model(), arrays, t)
  features = upper_features(_clip(corpus, name), UpperLayout.from_spec(moved))
  np.testing.assert_allclose(
    features["hand_keypoints"][t], _hand_keypoints_by_hand(data), atol=1e-5
  )


def test_float16_storage_precision(built, corpus) -> None:
  out, _ = built
  library = UpperBodyLibrary(out / "upper", split="all")
  layout = UpperLayout.from_spec(SPEC)
  for name in library.clip_names:
    exact = upper_features(_clip(corpus, name), layout)
    stored = library.clip(name)
    for feature in ("body_pos", "body_keypoints", "hand_keypoints"):
      error = np.linalg.norm(stored[feature].astype(np.float64) - exact[feature], axis=-1)
      assert error.max() < 1e-3, (name, feature, error.max())
    assert np.abs(stored["joint_pos"] - exact["joint_pos"]).max() < 1e-3
    assert np.abs(stored["lower_joint_pos"] - exact["lower_joint_pos"]).max() < 1e-3
    assert np.abs(stored["body_rot6d"] - exact["body_rot6d"]).max() < 3e-4
  # The documented bound: any point within 2 m of the base rounds to within 0.85 mm...
  points = np.random.default_rng(0).uniform(-2.0, 2.0, size=(20000, 3))
  _, worst = to_storage({"body_pos": points}, "test")
  assert worst < 0.85e-3
  # ... and a clip with a point where float16 cannot keep 1 mm is refused, not stored.
  with pytest.raises(ClipError, match="float16 rounding moves a point"):
    to_storage({"hand_keypoints": np.full((2, 2, 3, 3), 7.3)}, "far.npz")
  assert library.bytes_per_frame == 424
  assert PAPER_FRAMES * library.bytes_per_frame <= SIZE_BUDGET_BYTES
  print(
    f"M_u bytes/frame {library.bytes_per_frame}; 7 M frames: "
    f"{PAPER_FRAMES * library.bytes_per_frame / 1e9:.2f} GB"
  )


def test_split_is_deterministic_and_about_85_15() -> None:
  names = [f"CMU/{i:02d}/{i:02d}_{j:02d}_poses" for i in range(8) for j in range(5)]
  first = [split_of(n) for n in names]
  assert first == [split_of(n) for n in names]
  assert 0.7 <= first.count("train") / len(names) <= 0.95
  many = [split_of(f"clip_{i}") for i in range(4000)]
  assert abs(many.count("train") / len(many) - 0.85) < 0.02


def test_memmap_loader_round_trip(built, corpus) -> None:
  out, _ = built
  every = UpperBodyLibrary(out / "upper", split="all")
  train, held = UpperBodyLibrary(out / "upper"), UpperBodyLibrary(out / "upper", split="eval")
  assert held.clip_names == (corpus["upper_name"],)
  assert set(train.clip_names) == {"squat_deep", "walk_straight", "walk_turn"}
  assert train.num_frames + held.num_frames == every.num_frames
  assert isinstance(every.feature("hand_keypoints"), np.memmap)
  manifest = every.manifest
  assert manifest["features"]["hand_keypoints"] == {"shape": [2, 3, 3], "dtype": "float16"}
  assert manifest["joint_names"] == list(SPEC.upper_joints)
  # Global index in a split == the same frame in the full library.
  np.testing.assert_array_equal(
    held.frames(5)["joint_pos"], every.frames(train.num_frames + 5)["joint_pos"]
  )
  # A clip's stored features are its computed ones, rounded to float16.
  layout = UpperLayout.from_spec(SPEC)
  exact = upper_features(_clip(corpus, "walk_turn"), layout)
  stored = train.clip("walk_turn")
  for feature in stored:
    np.testing.assert_array_equal(stored[feature], exact[feature].astype(np.float16))
  clip, frame = train.locate(np.array([0, train.clip_offsets[1], train.num_frames - 1]))
  assert clip.tolist() == [0, 1, train.num_clips - 1]
  assert frame.tolist() == [0, 0, train.clip_offsets[-1] - train.clip_offsets[-2] - 1]
  batch = train.frames(np.array([3, 1, 2]), ["base_state"])
  assert batch["base_state"].dtype == np.float32 and batch["base_state"].shape == (3, 4)


def _rotate_about_z(clip: RobotClip, yaw: float, shift: np.ndarray) -> RobotClip:
  rot = rot_z(np.array(yaw))
  return replace(
    clip,
    body_pos_w=clip.body_pos_w @ rot.T + shift,
    body_rot_w=rot @ clip.body_rot_w,
    stored_body_lin_vel_w=clip.body_lin_vel_w @ rot.T,
    stored_body_ang_vel_w=clip.body_ang_vel_w @ rot.T,
  )


def test_heading_frame_features_ignore_where_the_clip_faces(corpus) -> None:
  clip = _clip(corpus, "walk_turn")
  turned = _rotate_about_z(clip, 2.1, np.array([3.0, -1.5, 0.0]))
  layout = LowerLayout.from_spec(SPEC)
  a, b = lower_features(clip, layout), lower_features(turned, layout)
  for name in a:
    np.testing.assert_allclose(a[name], b[name], atol=1e-9, err_msg=name)
  assert a["base_lin_vel"][:, 0].mean() == pytest.approx(0.6, abs=0.15)  # forward, whatever the yaw
  # The base frame of M_u is just as indifferent.
  upper = UpperLayout.from_spec(SPEC)
  ua, ub = upper_features(clip, upper), upper_features(turned, upper)
  np.testing.assert_allclose(ua["hand_keypoints"], ub["hand_keypoints"], atol=1e-9)


def test_lower_library_contents(built) -> None:
  out, _ = built
  walk = LowerBodyLibrary(out / "lower" / "walk")
  assert walk.clip_names == ("walk_straight[25:76]",)
  assert walk.stacked().shape == (51, 82)
  assert walk.window_starts().tolist() == list(range(48))
  assert walk.feature_slices["body_rot6d"] == slice(46, 82)
  vx = walk.feature("base_lin_vel")[:, 0]
  assert 0.6 < vx.mean() < 1.0
  squat = LowerBodyLibrary(out / "lower" / "squat")
  height = squat.feature("base_height")[:, 0]
  assert height.max() - height.min() > 0.2


# ----------------------------------------------------------------------------------------------
# M_l format version 2: reset-only base features


def _tilted_base(clip: RobotClip) -> tuple[RobotClip, dict[str, np.ndarray]]:
  """The clip with its base given a known motion (turning, rolling, pitching, bobbing), and the
  reset features computed by hand for it."""
  b = clip.body_index(SPEC.base_body)
  t = np.arange(clip.num_frames) / clip.fps
  yaw, pitch, roll = 1.0 + 0.8 * t, -0.3 + 0.1 * t, 0.2 * np.sin(t)
  rot = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], -1)).as_matrix()  # Rz Ry Rx
  ang_vel = np.broadcast_to([0.4, 0.1, 0.7], (len(t), 3))
  lin_vel_z = 0.25 * np.sin(3 * t)
  body_rot, body_ang_vel, body_lin_vel = (
    clip.body_rot_w.copy(),
    clip.body_ang_vel_w.copy(),
    clip.body_lin_vel_w.copy(),
  )
  body_rot[:, b], body_ang_vel[:, b], body_lin_vel[:, b, 2] = rot, ang_vel, lin_vel_z
  tilted = replace(
    clip,
    body_rot_w=body_rot,
    stored_body_ang_vel_w=body_ang_vel,
    stored_body_lin_vel_w=body_lin_vel,
  )
  # Rz(yaw)^T Rz(yaw) Ry(pitch) Rx(roll) = Ry(pitch) Rx(roll): its first and second columns.
  cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
  zero = np.zeros_like(t)
  expected = {
    "base_rot6d": np.stack([cp, zero, -sp, sp * sr, cr, cp * sr], -1),
    "base_ang_vel": np.stack(
      [
        np.cos(yaw) * 0.4 + np.sin(yaw) * 0.1,
        -np.sin(yaw) * 0.4 + np.cos(yaw) * 0.1,
        np.full_like(t, 0.7),
      ],
      -1,
    ),
    "base_lin_vel_z": lin_vel_z[:, None],
  }
  return tilted, expected


def test_reset_features_match_a_hand_computed_base_motion(corpus) -> None:
  tilted, expected = _tilted_base(_clip(corpus, "walk_turn"))
  features = lower_features(tilted, LowerLayout.from_spec(SPEC))
  assert set(RESET_FEATURES) <= set(features)
  for name in RESET_FEATURES:
    np.testing.assert_allclose(features[name], expected[name], atol=1e-12, err_msg=name)


def test_reset_features_ignore_where_the_clip_faces(corpus) -> None:
  tilted, _ = _tilted_base(_clip(corpus, "walk_turn"))
  turned = _rotate_about_z(tilted, -2.4, np.array([-1.0, 5.0, 0.0]))
  layout = LowerLayout.from_spec(SPEC)
  a, b = lower_features(tilted, layout), lower_features(turned, layout)
  for name in RESET_FEATURES:
    np.testing.assert_allclose(a[name], b[name], atol=1e-9, err_msg=name)
  assert np.abs(a["base_rot6d"] - np.array(UPRIGHT_ROT6D)).max() > 0.1  # really tilted


def test_stacked_holds_the_amp_features_only(built, corpus) -> None:
  out, _ = built
  walk = LowerBodyLibrary(out / "lower" / "walk")
  assert walk.version == 2 and walk.manifest["version"] == 2 and walk.has_reset_features
  assert set(RESET_FEATURES) <= set(walk.features)
  assert tuple(walk.manifest["stacked_layout"]) == LOWER_STATE_FEATURES
  assert walk.manifest["stacked_size"] == 82
  stacked = walk.stacked()
  expected = np.concatenate(
    [walk.feature(f).reshape(walk.num_frames, -1) for f in LOWER_STATE_FEATURES], axis=1
  )
  assert stacked.shape == (51, 82) and stacked.dtype == np.float32
  np.testing.assert_array_equal(stacked, expected)
  # The stored reset features are those of the clip's frames 25..75 (the manifest's window).
  clip = load_clip(
    next(c for c in find_clips(corpus["clips"]) if c.name == "walk_straight"),
    "oli",
    SPEC.lower_joints,
    LowerLayout.from_spec(SPEC).bodies,
  )
  features = lower_features(clip, LowerLayout.from_spec(SPEC))
  for name in RESET_FEATURES:
    np.testing.assert_allclose(walk.feature(name), features[name][25:76], atol=1e-6, err_msg=name)
  index = np.array([0, 7, 50])
  frames = walk.reset_frames(index)
  assert {k: v.shape for k, v in frames.items()} == {
    "base_height": (3,),
    "base_rot6d": (3, 6),
    "base_lin_vel": (3, 3),
    "base_ang_vel": (3, 3),
    "joint_pos": (3, 12),
    "joint_vel": (3, 12),
  }
  assert all(v.dtype == np.float32 for v in frames.values())
  np.testing.assert_array_equal(frames["base_height"], walk.feature("base_height")[index, 0])
  np.testing.assert_array_equal(frames["base_lin_vel"][:, :2], walk.feature("base_lin_vel")[index])
  np.testing.assert_array_equal(
    frames["base_lin_vel"][:, 2], walk.feature("base_lin_vel_z")[index, 0]
  )
  np.testing.assert_array_equal(frames["base_rot6d"], walk.feature("base_rot6d")[index])
  np.testing.assert_array_equal(frames["base_ang_vel"], walk.feature("base_ang_vel")[index])
  np.testing.assert_array_equal(frames["joint_pos"], walk.feature("joint_pos")[index])
  with pytest.raises(IndexError, match=r"outside 0\.\.50"):
    walk.reset_frames(np.array([51]))


def _as_version(src: Path, dst: Path, version: int, drop: tuple[str, ...] = ()) -> Path:
  """A copy of library `src` at `dst` whose manifest says `version`, without the `drop` features."""
  shutil.copytree(src, dst)
  manifest = json.loads((dst / "manifest.json").read_text())
  for name in drop:
    (dst / f"{name}.npy").unlink()
    del manifest["features"][name]
  manifest["version"] = version
  (dst / "manifest.json").write_text(json.dumps(manifest))
  return dst


def test_version_1_library_opens_stacks_the_same_and_resets_upright(built, tmp_path) -> None:
  out, _ = built
  v2 = LowerBodyLibrary(out / "lower" / "walk")
  path = _as_version(out / "lower" / "walk", tmp_path / "walk_v1", 1, RESET_FEATURES)
  v1 = LowerBodyLibrary(path)
  assert v1.version == 1 and not v1.has_reset_features
  assert not set(RESET_FEATURES) & set(v1.features)
  np.testing.assert_array_equal(v1.stacked(), v2.stacked())
  index = np.array([3, 4, 40])
  with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    frames = v1.reset_frames(index)
    v1.reset_frames(index[:1])
  assert len(caught) == 1
  message = str(caught[0].message)
  assert str(path) in message and "version 1" in message and "rebuild" in message
  np.testing.assert_array_equal(frames["base_rot6d"], np.tile(UPRIGHT_ROT6D, (3, 1)))
  yaw_rate = v2.feature("yaw_rate")[index, 0]
  np.testing.assert_array_equal(frames["base_ang_vel"][:, :2], np.zeros((3, 2)))
  np.testing.assert_array_equal(frames["base_ang_vel"][:, 2], yaw_rate)
  np.testing.assert_array_equal(frames["base_lin_vel"][:, 2], np.zeros(3))
  exact = v2.reset_frames(index)
  for name in ("base_height", "joint_pos", "joint_vel"):
    np.testing.assert_array_equal(frames[name], exact[name], err_msg=name)
  np.testing.assert_array_equal(frames["base_lin_vel"][:, :2], exact["base_lin_vel"][:, :2])


def test_unknown_library_version_is_refused(built, tmp_path) -> None:
  out, _ = built
  path = _as_version(out / "lower" / "walk", tmp_path / "walk_v3", 3)
  with pytest.raises(ValueError, match=re.escape(str(path / "manifest.json")) + ": version 3"):
    LowerBodyLibrary(path)


def test_manifest_errors(corpus, tmp_path) -> None:
  clips = find_clips(corpus["clips"])

  def plan(text: str, kind: str = "walk"):
    path = tmp_path / "m.yaml"
    path.write_text(text)
    return plan_lower_library(path, clips, SPEC, kind)

  with pytest.raises(ManifestError, match=r"m\.yaml: clips\[1\] \(name 'nope'\): no such clip"):
    plan("clips:\n  - name: walk_straight\n  - name: nope\n")
  with pytest.raises(ManifestError, match=r"clips\[0\].*end_s 9 s is not inside.*0 <= start_s"):
    plan("clips: [{name: walk_straight, start_s: 1.0, end_s: 9}]")
  with pytest.raises(ManifestError, match="expected at least 4"):
    plan("clips: [{name: walk_straight, start_s: 1.0, end_s: 1.02}]")
  with pytest.raises(ManifestError, match=r"start_s: 'soon' is not a number"):
    plan("clips: [{name: walk_straight, start_s: soon}]")
  with pytest.raises(ManifestError, match=r"unknown keys \['stop_s'\]"):
    plan("clips: [{name: walk_straight, stop_s: 1}]")
  with pytest.raises(ManifestError, match="kind: 'walk', but it was given as the squat manifest"):
    plan("kind: walk\nclips: [walk_straight]\n", "squat")
  with pytest.raises(ManifestError, match=r"other_robot'\): the clip file cannot be used.*'g1'"):
    plan("clips: [{name: other_robot}]")
  with pytest.raises(ManifestError, match="not valid YAML"):
    plan("clips: [{name: walk")
  # A name YAML would read as an octal number stays a name, and a unique file name is enough.
  nested = tmp_path / "amass" / "CMU" / "07"
  nested.mkdir(parents=True)
  (nested / "07_01.npz").write_bytes((corpus["clips"] / "walk_straight.npz").read_bytes())
  result = plan_lower_library(
    _write(tmp_path / "n.yaml", "clips: [{name: 07_01, end_s: 1.0}]"),
    find_clips(tmp_path / "amass"),
    SPEC,
    "walk",
  )
  assert result.items[0].clip.name == "CMU/07/07_01" and result.items[0].stop == 51


def _write(path: Path, text: str) -> Path:
  path.write_text(text)
  return path


def test_candidate_proposals_rank_walks_and_squats(corpus, tmp_path) -> None:
  walk = propose_candidates(
    corpus["clips"], "walk", SPEC, tmp_path / "walk.yaml", log=lambda _: None
  )
  names = [c.name for c in walk.candidates]
  assert names.index("walk_straight") < names.index("squat_deep")
  assert names[0] in ("walk_straight", "walk_turn") and walk.candidates[0].passes
  assert {Path(f).name for f, _ in walk.failures} == {"broken.npz", "other_robot.npz"}
  squat = propose_candidates(
    corpus["clips"], "squat", SPEC, tmp_path / "squat.yaml", log=lambda _: None
  )
  names = [c.name for c in squat.candidates]
  assert names[0] == "squat_deep" and names.index("squat_deep") < names.index("walk_straight")
  # The proposal is a valid manifest for the build.
  proposed = read_manifest(tmp_path / "squat.yaml")
  assert proposed.kind == "squat" and proposed.entries[0].name == "squat_deep"
  assert "[synthetic]" in (proposed.entries[0].note or "")
  plan = plan_lower_library(tmp_path / "squat.yaml", find_clips(corpus["clips"]), SPEC, "squat")
  # Only candidates that meet the criteria become entries; the others are listed as comments.
  assert len(plan.items) == sum(c.passes for c in squat.candidates)
  text = (tmp_path / "squat.yaml").read_text()
  assert all(f"# not taken: {c.name}" in text for c in squat.candidates if not c.passes)


def _gaits(*sections: tuple[float, float, float], fps: float = 10.0) -> BaseMotion:
  """A base that moves at (v_x, v_y) for `seconds`, section after section, level and unturned."""
  vel = np.concatenate([np.tile([vx, vy, 0.0], (round(t * fps), 1)) for t, vx, vy in sections])
  n = len(vel)
  return BaseMotion(np.tile(np.eye(3), (n, 1, 1)), vel, np.zeros(n), np.full(n, 0.86))


def test_several_windows_per_clip_and_walks_in_any_direction() -> None:
  # 4 s forward at 0.8 m/s, 4 s sideways (left) at 0.5, 4 s backward at 0.6, 3 s standing.
  motion = _gaits((4, 0.8, 0.0), (4, 0.0, 0.5), (4, -0.6, 0.0), (3, 0.0, 0.0))
  args = ("09_12", motion, 10.0, "walk", 3.0, 0.5)
  # Forward only: the forward window (the earliest of the equally good ones); nothing else
  # passes, so nothing else is taken however many are allowed.
  (forward,) = window_candidates(*args, count=4)
  assert (forward.start_s, forward.end_s, forward.passes) == (0.0, 3.0, True)
  assert window_candidates(*args) == [forward]
  # Any direction: the three steady walks, 31 frames each, none overlapping; standing still fails.
  # (Their scores are 0 up to rounding, so their order is not asserted.)
  windows = sorted(window_candidates(*args, count=4, direction="any"), key=lambda c: c.start_s)
  assert [(c.start_s, c.end_s) for c in windows] == [(0.0, 3.0), (4.0, 7.0), (8.0, 11.0)]
  assert all(c.passes and c.score == pytest.approx(0.0, abs=1e-9) for c in windows)
  assert "v_x +0.00+-0.00 m/s, v_y +0.50+-0.00" in windows[1].note()
  assert "v_x -0.60+-0.00 m/s, v_y +0.00+-0.00" in windows[2].note()
  assert len(window_candidates(*args, count=2, direction="any")) == 2
  # A sway across the direction of travel (v_y std 0.35 m/s, above WALK_MAX_SPEED_STD) is part of
  # the gait; the same swing in speed along it is not steady walking.
  t = np.arange(50) / 10.0
  swing = 0.35 * np.sqrt(2.0) * np.sin(2 * np.pi * t)
  for vel, steady in (((-0.6, swing), True), ((-0.6 + swing, 0.0), False)):
    sway = _gaits((5, 0.0, 0.0))
    sway.lin_vel[:, 0], sway.lin_vel[:, 1] = vel
    (window,) = window_candidates("sway", sway, 10.0, "walk", 3.0, 0.5, direction="any")
    assert window.passes is steady, vel
  # The best window is kept even when it fails: a clip of standing still.
  (still,) = window_candidates("still", _gaits((5, 0.0, 0.0)), 10.0, "walk", 3.0, 0.5, count=3)
  assert not still.passes and still.start_s == 0.0


def test_several_windows_proposed_and_bad_options_named(corpus, tmp_path, capsys) -> None:
  out = tmp_path / "walk.yaml"
  args = ["dataset", "propose", str(corpus["clips"]), "--kind", "walk", "--out", str(out)]
  assert main([*args, "--per-clip", "3", "--any-direction", "--window-s", "0.5"]) == 1
  text = out.read_text()
  assert "up to 3 non-overlapping windows of each clip, walking in any direction" in text
  entries = read_manifest(out).entries
  straight = [e for e in entries if e.name == "walk_straight"]
  assert len(straight) >= 2 and len({e.start_s for e in straight}) == len(straight)
  plan = plan_lower_library(out, find_clips(corpus["clips"]), SPEC, "walk")
  assert len(plan.items) == len(entries)
  capsys.readouterr()
  for bad, expected in (
    (["--kind", "squat", "--any-direction"], "direction 'any' applies to walk proposals only"),
    (["--per-clip", "0"], "per_clip must be at least 1, got 0"),
    (["--window-s", "-1"], "window_s must be a positive number of seconds, got -1.0"),
  ):
    assert main([*args, *bad]) == 2
    assert expected in capsys.readouterr().err


def test_report_files(built) -> None:
  out, _ = built
  png = (out / "report.png").read_bytes()
  assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
  stats = json.loads((out / "report.json").read_text())
  assert stats["libraries"]["upper"]["synthetic_clips"] == 4
  assert stats["corpus"]["synthetic"] == "corpus (synthetic)"
  assert stats["libraries"]["walk"]["clips"] == 1 and stats["libraries"]["squat"]["frames"] == 126
  assert stats["libraries"]["upper"]["size_gb_at_7M_frames"] == pytest.approx(2.968)
  assert stats["dataset"] == str(out.resolve())
  text = (out / "report.txt").read_text()
  assert "(synthetic)" in text and "other_robot.npz" in text


def test_cli_end_to_end(corpus, tmp_path, capsys) -> None:
  out = tmp_path / "ds"
  args = ["dataset", "build", str(corpus["clips"]), "--robot", "oli", "--out", str(out)]
  code = main([*args, "--walk", str(corpus["walk"]), "--squat", str(corpus["squat"])])
  captured = capsys.readouterr()
  assert code == 1
  assert "broken.npz" in captured.err and "other_robot.npz" in captured.err
  assert "424 bytes/frame" in captured.out and "2.97 GB" in captured.out
  assert UpperBodyLibrary(out / "upper", split="all").num_clips == 4
  assert {p.name for p in out.iterdir()} >= {"upper", "lower", "dataset.json", "report.png"}

  assert main(["dataset", "report", str(out)]) == 0
  assert "M_l walk: 1 clip," in capsys.readouterr().out

  proposal = tmp_path / "squat.yaml"
  code = main(
    ["dataset", "propose", str(corpus["clips"]), "--kind", "squat", "--out", str(proposal)]
  )
  assert code == 1  # the two bad files are reported here too
  assert yaml.safe_load(proposal.read_text())["clips"][0]["name"] == "squat_deep"

  # A manifest error stops the build before anything is written; the old dataset stays.
  bad = _write(tmp_path / "bad.yaml", "clips: [{name: walk_straight, end_s: 30}]")
  before = (out / "dataset.json").read_text()
  assert main([*args, "--walk", str(bad)]) == 2
  err = capsys.readouterr().err
  assert str(bad) in err and "clips[0] (name 'walk_straight')" in err and "expected" in err
  assert (out / "dataset.json").read_text() == before
  assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_failed_build_leaves_nothing_behind(corpus, tmp_path, monkeypatch) -> None:
  import cwi.datasets.report as report

  def explode(*_args, **_kwargs):
    raise RuntimeError("disk full")

  monkeypatch.setattr(report, "write_report", explode)
  with pytest.raises(RuntimeError, match="disk full"):
    build_dataset(corpus["clips"], "oli", tmp_path / "ds", log=lambda _: None)
  assert list(tmp_path.iterdir()) == []


def test_frame_math_round_trips() -> None:
  rng = np.random.default_rng(1)
  quat = rng.normal(size=(50, 4))
  rot = wxyz_to_matrix(quat)
  np.testing.assert_allclose(
    rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
  )
  from cwi.geometry import rot6d_to_matrix

  np.testing.assert_allclose(rot6d_to_matrix(rot6d(rot)), rot, atol=1e-12)
  np.testing.assert_allclose(
    rot6d_to_matrix(rot6d(rot).astype(np.float16).astype(np.float64)), rot, atol=2e-3
  )
