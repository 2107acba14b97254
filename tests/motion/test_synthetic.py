"""Synthetic motions: valid canonical clips, exact rotation/position agreement, planted feet that do
not slide, commanded speed and depth, smooth gestures, determinism."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cwi.motion.human import CANONICAL_JOINTS, HumanMotion
from cwi.motion.synthetic import (
  foot_contacts,
  human_skeleton,
  squat,
  synthetic_corpus,
  upper_body,
  walk,
)

FOOT_JOINTS = ("left_ankle", "left_toe", "right_ankle", "right_toe")
CLIPS = {
  "walk": lambda: walk(5.0, 1.2, 0.0, None, 1),
  "walk_fast": lambda: walk(4.0, 1.6, 0.0, None, 2),
  "walk_turn": lambda: walk(6.0, 1.0, 0.5, None, 3),
  "walk_backward": lambda: walk(4.0, -0.5, 0.0, None, 4),
  "walk_sideways": lambda: walk(4.0, 0.0, 0.0, None, 5, lateral_mps=0.25),
  "walk_tall_30fps": lambda: walk(4.0, 1.3, -0.3, None, 6, 30.0, height_m=1.9),
  "squat": lambda: squat(6.0, 0.35, 3.0, 7),
  "upper_body": lambda: upper_body(12.0, 8),
}


@pytest.fixture(scope="module")
def clips() -> dict[str, HumanMotion]:
  return {name: make() for name, make in CLIPS.items()}


def _matrices(motion: HumanMotion) -> np.ndarray:
  xyzw = motion.rotations[..., [1, 2, 3, 0]].reshape(-1, 4)
  return Rotation.from_quat(xyzw).as_matrix().reshape(*motion.rotations.shape[:2], 3, 3)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
  cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
  return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _bend_deg(motion: HumanMotion, side: str, upper: str, middle: str, lower: str) -> np.ndarray:
  """Flexion at the middle joint: 0 when the limb is straight."""
  a, b, c = (motion.position(f"{side}_{j}") for j in (upper, middle, lower))
  return _angle_deg(b - a, c - b)


def test_skeleton_rest_pose_is_canonical_t_pose():
  sk = human_skeleton()
  rest = {name: sk.rest(name) for name in sk.joint_names}
  assert sk.joint_names == CANONICAL_JOINTS
  assert rest["left_ankle"][2] == pytest.approx(0.08, abs=0.01)
  assert rest["left_toe"][2] == pytest.approx(0.03, abs=0.01)
  assert rest["left_toe"][0] > rest["left_ankle"][0] + 0.08  # facing +X
  assert rest["left_hip"][2] / sk.height_m == pytest.approx(0.53, abs=0.01)
  assert rest["head"][2] / sk.height_m == pytest.approx(0.87, abs=0.02)
  for side, sign in (("left", 1.0), ("right", -1.0)):
    arm = np.array([rest[f"{side}_{j}"] for j in ("shoulder", "elbow", "wrist", "hand")])
    assert np.all(sign * np.diff(arm[:, 1]) > 0.04)  # arms out along +Y (left) / -Y (right)
    np.testing.assert_allclose(arm[:, [0, 2]], arm[:1, [0, 2]].repeat(4, 0), atol=1e-12)
    assert sign * rest[f"{side}_hip"][1] > 0
  np.testing.assert_allclose(human_skeleton(1.9).rest_positions, sk.rest_positions * 1.9 / 1.7)


@pytest.mark.parametrize("name", list(CLIPS))
def test_clip_is_valid_finite_and_labelled_synthetic(clips, name):
  motion = clips[name].validate()
  assert motion.joint_names == CANONICAL_JOINTS
  for array in (motion.positions, motion.rotations, motion.rest_positions):
    assert np.all(np.isfinite(array))
  np.testing.assert_allclose(np.linalg.norm(motion.rotations, axis=-1), 1.0, atol=1e-9)
  source = motion.source
  assert source["format"] == "synthetic"
  assert source["generator"] == ("upper_body" if name == "upper_body" else name.partition("_")[0])
  assert source["name"] == f"synthetic_{source['generator']}_{source['seed']:03d}"
  assert all(isinstance(v, (str, int, float)) for v in source.values())


@pytest.mark.parametrize("name", list(CLIPS))
def test_rotations_move_rest_bones_onto_positions(clips, name):
  motion = clips[name]
  rot = _matrices(motion)
  for child, parent in enumerate(motion.parents):
    if parent < 0:
      continue
    bone = motion.rest_positions[child] - motion.rest_positions[parent]
    moved = np.einsum("tab,b->ta", rot[:, parent], bone)
    np.testing.assert_allclose(
      moved, motion.positions[:, child] - motion.positions[:, parent], atol=1e-9
    )


@pytest.mark.parametrize("name", list(CLIPS))
def test_planted_feet_do_not_slide_and_stay_at_rest_height(clips, name):
  motion = clips[name]
  contacts = foot_contacts(motion)
  assert set(contacts) == set(FOOT_JOINTS)
  for joint, planted in contacts.items():
    position = motion.position(joint)
    speed = np.linalg.norm(np.diff(position[:, :2], axis=0), axis=-1) * motion.fps
    both = planted[1:] & planted[:-1]
    assert both.sum() > 0.2 * motion.num_frames, joint
    assert speed[both].max() < 0.02, joint
    rest_z = motion.rest_positions[motion.index(joint), 2]
    np.testing.assert_allclose(position[planted, 2], rest_z, atol=1e-6, err_msg=joint)
    # No foot joint ever sinks below its rest height (the ground).
    assert position[:, 2].min() > rest_z - 1e-6, joint


@pytest.mark.parametrize("name", [n for n in CLIPS if n.startswith("walk")])
def test_walk_alternates_feet_and_swing_foot_clears_the_ground(clips, name):
  motion = clips[name]
  contacts = foot_contacts(motion)
  # Walking, not running: some toe is always down; each foot spends time in the air.
  assert np.all(contacts["left_toe"] | contacts["right_toe"])
  for side in ("left", "right"):
    swing = ~contacts[f"{side}_toe"]
    assert 0.25 < swing.mean() < 0.55
    toe = motion.position(f"{side}_toe")[:, 2]
    rest_z = motion.rest_positions[motion.index(f"{side}_toe"), 2]
    # The middle half of every swing is clear of the ground, by a few cm at its peak.
    edges = np.flatnonzero(np.diff(swing.astype(int)))
    for start, end in itertools.pairwise(edges):
      if swing[start + 1] and end - start > 4:
        middle = toe[start + 1 + (end - start) // 4 : end - (end - start) // 4]
        assert middle.min() > rest_z + 0.01 and middle.max() > rest_z + 0.04


@pytest.mark.parametrize(
  ("name", "speed", "lateral"),
  [
    ("walk", 1.2, 0.0),
    ("walk_fast", 1.6, 0.0),
    ("walk_backward", -0.5, 0.0),
    ("walk_sideways", 0.0, 0.25),
  ],
)
def test_straight_walk_moves_at_the_commanded_velocity(clips, name, speed, lateral):
  motion = clips[name]
  pelvis = motion.position("pelvis")
  velocity = (pelvis[-1, :2] - pelvis[0, :2]) / motion.duration
  np.testing.assert_allclose(velocity, [speed, lateral], atol=0.1 * math.hypot(speed, lateral))


@pytest.mark.parametrize(
  ("name", "speed", "yaw_rate"), [("walk_turn", 1.0, 0.5), ("walk_tall_30fps", 1.3, -0.3)]
)
def test_turning_walk_keeps_speed_and_turns_at_the_commanded_rate(clips, name, speed, yaw_rate):
  motion = clips[name]
  pelvis = motion.position("pelvis")
  path_speed = np.linalg.norm(np.diff(pelvis[:, :2], axis=0), axis=-1) * motion.fps
  assert path_speed.mean() == pytest.approx(speed, rel=0.1)
  # Heading from the pelvis's forward axis (pelvic rotation swings it a few degrees per step).
  forward = _matrices(motion)[:, motion.index("pelvis"), :, 0]
  heading = np.unwrap(np.arctan2(forward[:, 1], forward[:, 0]))
  assert (heading[-1] - heading[0]) / motion.duration == pytest.approx(yaw_rate, abs=0.05)


def test_walk_has_human_bob_knees_and_opposite_arm_swing(clips):
  motion = clips["walk"]
  pelvis_z = motion.position("pelvis")[:, 2]
  assert 0.02 < pelvis_z.max() - pelvis_z.min() < 0.07
  for side in ("left", "right"):
    knee = _bend_deg(motion, side, "hip", "knee", "ankle")
    assert knee.min() > 3.0 and knee.max() < 75.0
  # The right hand is ahead of the pelvis when the left foot is (and vice versa).
  pelvis_x = motion.position("pelvis")[:, 0]
  left_foot = motion.position("left_ankle")[:, 0] - pelvis_x
  right_hand = motion.position("right_wrist")[:, 0] - pelvis_x
  left_hand = motion.position("left_wrist")[:, 0] - pelvis_x
  assert np.corrcoef(left_foot, right_hand)[0, 1] > 0.6
  assert np.corrcoef(left_foot, left_hand)[0, 1] < -0.6


def test_squat_reaches_the_commanded_depth_and_leans_forward(clips):
  motion = clips["squat"]
  pelvis = motion.position("pelvis")
  assert pelvis[:, 2].max() - pelvis[:, 2].min() == pytest.approx(0.35, abs=0.02)
  deepest = int(np.argmin(pelvis[:, 2]))
  assert deepest / motion.fps == pytest.approx(1.5, abs=0.05)  # period_s / 2
  knee = _bend_deg(motion, "left", "hip", "knee", "ankle")
  assert 70.0 < knee[deepest] < 140.0
  torso = motion.position("neck") - pelvis
  assert torso[deepest, 0] > 0.1  # chest over the knees, not behind the feet
  assert pelvis[deepest, 0] < pelvis[0, 0] - 0.05  # hips go back


def test_upper_body_is_smooth_and_within_joint_ranges(clips):
  motion = clips["upper_body"]
  assert len(motion.source["gestures"].split(",")) >= 3
  # The same clip sampled twice as fast: a step in velocity would double the peak acceleration,
  # a smooth curve keeps it.
  fast = upper_body(12.0, 8, 100.0)
  np.testing.assert_allclose(fast.positions[::2], motion.positions, atol=1e-9)

  def peak_acceleration(m: HumanMotion) -> float:
    return float(np.abs(np.diff(m.positions, 2, axis=0)).max() * m.fps**2)

  assert peak_acceleration(fast) < 1.3 * peak_acceleration(motion)
  hand_speed = np.linalg.norm(np.diff(motion.positions, axis=0), axis=-1).max() * motion.fps
  assert hand_speed < 5.0
  for side in ("left", "right"):
    elbow = _bend_deg(motion, side, "shoulder", "elbow", "wrist")
    assert elbow.min() >= 0.0 and elbow.max() < 150.0
    assert _bend_deg(motion, side, "hip", "knee", "ankle").max() < 25.0
  pelvis_up = _matrices(motion)[:, motion.index("pelvis"), :, 2]
  chest_up = _matrices(motion)[:, motion.index("chest"), :, 2]
  assert _angle_deg(pelvis_up, chest_up).max() < 45.0


@pytest.mark.parametrize(
  "make",
  [
    lambda s: walk(3.0, 1.1, 0.2, None, s),
    lambda s: squat(3.0, 0.3, 2.5, s),
    lambda s: upper_body(6.0, s),
  ],
)
def test_same_seed_same_clip(make):
  a, b = make(11), make(11)
  np.testing.assert_array_equal(a.positions, b.positions)
  np.testing.assert_array_equal(a.rotations, b.rotations)
  assert a.source == b.source


def test_upper_body_seed_changes_the_clip():
  a, b = upper_body(6.0, 11), upper_body(6.0, 12)
  assert np.abs(a.positions - b.positions).max() > 0.1


def test_corpus_is_small_varied_and_synthetic():
  corpus = synthetic_corpus(seed=3, num_upper=2, num_walk=5, num_squat=2)
  assert [m.source["generator"] for m in corpus] == ["walk"] * 5 + ["squat"] * 2 + [
    "upper_body"
  ] * 2
  names = [m.name for m in corpus]
  assert len(set(names)) == len(names) and names[0] == "synthetic_walk_000"
  assert all(m.source["format"] == "synthetic" for m in corpus)
  walks = corpus[:5]
  assert len({round(float(m.source["speed_mps"]), 3) for m in walks}) == 5
  assert any(float(m.source["yaw_rate"]) != 0 for m in walks)
  assert any(float(m.source["speed_mps"]) < 0 for m in walks)
  assert corpus[5].source["depth_m"] != corpus[6].source["depth_m"]
  assert corpus[7].source["gestures"] != corpus[8].source["gestures"]
  again = synthetic_corpus(seed=3, num_upper=2, num_walk=5, num_squat=2)
  assert all(np.array_equal(a.positions, b.positions) for a, b in zip(corpus, again, strict=True))


def test_bad_arguments_are_refused():
  with pytest.raises(ValueError, match="too fast"):
    walk(3.0, 3.0, 0.0, 1.2)
  with pytest.raises(ValueError, match="depth_m"):
    squat(3.0, 0.9)
  with pytest.raises(ValueError, match="seed"):
    upper_body(3.0, -1)
  with pytest.raises(ValueError, match="gestures"):
    upper_body(3.0, 0, gestures=("juggling",))
  motion = walk(2.0)
  with pytest.raises(ValueError, match="not a clip made by"):
    foot_contacts(replace(motion, source={**motion.source, "format": "bvh"}))
