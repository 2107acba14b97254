"""The synthetic default dataset and the expert AMP windows drawn from it."""

import json

import numpy as np
import pytest
import torch

from cwi.datasets.lower import LowerBodyLibrary
from cwi.datasets.upper import UpperBodyLibrary
from cwi.env.data import ExpertWindows, ensure_synthetic_dataset, synthetic_dataset_dir


@pytest.fixture(scope="module")
def dataset(oli_dataset):
  return oli_dataset


def test_synthetic_dataset_has_every_library_and_is_labelled(dataset) -> None:
  upper = UpperBodyLibrary(dataset / "upper", split="all")
  assert upper.num_clips == 9 and upper.num_frames > 3000
  for kind in ("walk", "squat"):
    lower = LowerBodyLibrary(dataset / "lower" / kind)
    assert lower.num_clips >= 1 and lower.kind == kind
  report = json.loads((dataset / "report.json").read_text())
  assert report["libraries"]["upper"]["synthetic_clips"] == 9
  # Cached: a second call finds it and builds nothing.
  stamp = (dataset / "dataset.json").stat().st_mtime_ns
  assert ensure_synthetic_dataset("oli", dataset) == dataset
  assert (dataset / "dataset.json").stat().st_mtime_ns == stamp
  assert not list(dataset.parent.glob(".*.tmp"))


def test_expert_windows_stay_within_clips(dataset) -> None:
  lib = LowerBodyLibrary(dataset / "lower" / "walk")
  windows = ExpertWindows(dataset / "lower" / "walk")
  batch = windows.sample(256, torch.Generator().manual_seed(0))
  assert batch.shape == (256, 4, windows.feature_dim) and windows.feature_dim == 82
  stacked = torch.as_tensor(lib.stacked())
  offsets = lib.clip_offsets
  for w in batch[:32]:
    rows = torch.nonzero((stacked == w[0]).all(dim=1)).ravel()
    start = int(rows[0])
    assert torch.equal(stacked[start : start + 4], w)
    clip = int(np.searchsorted(offsets, start, side="right")) - 1
    assert start + 4 <= offsets[clip + 1], "window crosses a clip boundary"


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path) -> None:
  monkeypatch.setenv("CWI_CACHE_DIR", str(tmp_path))
  assert synthetic_dataset_dir("g1").parent == tmp_path / "synthetic_datasets"


def test_upper_reference_on_device_matches_the_library(dataset) -> None:
  from cwi.env.reference import UpperReference

  ref = UpperReference(dataset / "upper", split="all")
  lib = UpperBodyLibrary(dataset / "upper", split="all")
  assert ref.num_frames == lib.num_frames and ref.bytes_per_frame == 248
  index = torch.tensor([0, 17, lib.num_frames - 1])
  got = ref.frames(index)
  for name in ("joint_pos", "hand_keypoints", "body_pos"):
    want = torch.as_tensor(np.asarray(lib.feature(name)[index.numpy()], dtype=np.float32))
    assert torch.equal(got[name], want)
  # K_u keypoints recomputed from the link poses agree with the stored ones to float16 rounding.
  stored = torch.as_tensor(
    np.asarray(lib.feature("body_keypoints")[index.numpy()], dtype=np.float32)
  )
  assert torch.allclose(got["body_keypoints"], stored, atol=2e-3)


def test_advancing_stops_at_the_clip_end(dataset) -> None:
  from cwi.env.reference import UpperReference

  ref = UpperReference(dataset / "upper", split="all")
  end = int(ref.clip_offsets[1])
  nxt, ended = ref.advance(torch.tensor([0, end - 2, end - 1]))
  assert nxt.tolist() == [1, end - 1, end - 1] and ended.tolist() == [False, False, True]


def test_rot6d_twins_agree() -> None:
  from cwi.env.reference import rot6d_to_matrix_torch
  from cwi.geometry import rot6d_to_matrix

  six = np.random.default_rng(0).normal(size=(50, 6))
  want = rot6d_to_matrix(six)
  assert np.allclose(rot6d_to_matrix_torch(torch.as_tensor(six)).numpy(), want, atol=1e-12)
