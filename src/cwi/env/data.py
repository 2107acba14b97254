"""Data the environment reads: the CWI dataset of a robot (a real one, or the synthetic default)
and the expert side of AMP (windows of the lower-body state from M_l).

Without a dataset path every task uses a synthetic dataset, built once per robot from
`cwi.motion.synthetic` through the same pipeline as real mocap (retarget -> proposed manifests ->
`build_dataset`) and cached, so every task runs on a fresh machine.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch

from cwi.datasets import DATASET_FILE
from cwi.datasets.lower import AMP_WINDOW, LowerBodyLibrary

SYNTHETIC_DATASET_VERSION = 3
"""Bump when the synthetic corpus or the retargeter changes what a cached dataset holds."""


def synthetic_dataset_dir(robot: str) -> Path:
  """Where the synthetic dataset of `robot` is cached ($CWI_CACHE_DIR or ~/.cache/cwi)."""
  root = Path(os.environ.get("CWI_CACHE_DIR", Path.home() / ".cache" / "cwi"))
  return root / "synthetic_datasets" / f"{robot}-v{SYNTHETIC_DATASET_VERSION}"


def ensure_synthetic_dataset(robot: str, out: str | Path | None = None, seed: int = 0) -> Path:
  """The cached synthetic dataset of `robot`, built first if it is not there (about 10 s)."""
  from cwi.datasets import build_dataset
  from cwi.datasets.lower import propose_candidates
  from cwi.motion.synthetic import synthetic_corpus
  from cwi.retarget.pipeline import RetargetPipeline

  out = Path(out) if out is not None else synthetic_dataset_dir(robot)
  if (out / DATASET_FILE).is_file():
    return out
  out.parent.mkdir(parents=True, exist_ok=True)
  work = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
  try:
    clips = work / "clips"
    pipeline = RetargetPipeline(robot)
    for motion in synthetic_corpus(seed):
      pipeline.retarget(motion).save(clips / f"{motion.name}.npz")
    manifests = {}
    for kind in ("walk", "squat"):
      manifests[kind] = work / f"{kind}.yaml"
      propose_candidates(clips, kind, robot, manifests[kind], log=lambda _: None)
    build_dataset(clips, robot, out, manifests["walk"], manifests["squat"], log=lambda _: None)
  finally:
    shutil.rmtree(work, ignore_errors=True)
  return out


def resolve_dataset(dataset: str | Path, robot: str) -> Path:
  """The dataset folder a task reads: `dataset`, or the robot's synthetic one when it is "".

  A given folder must be a CWI dataset of this robot (`cwi dataset build`); anything else is
  refused here, naming the folder, before the env has built anything."""
  if str(dataset) == "":
    return ensure_synthetic_dataset(robot)
  path = Path(dataset)
  meta = path / DATASET_FILE
  if not meta.is_file():
    raise FileNotFoundError(
      f"{path}: not a CWI dataset (no {DATASET_FILE}); build one with `cwi dataset build`, "
      "or pass no dataset to use the synthetic one"
    )
  built_for = json.loads(meta.read_text()).get("robot")
  if built_for != robot:
    raise ValueError(f"{meta}: robot '{built_for}', but the task is for '{robot}'")
  return path


def library_paths(dataset: str | Path) -> dict[str, Path]:
  """The libraries of a dataset by name (`upper`, `walk`, `squat`), from its dataset.json."""
  meta = Path(dataset) / DATASET_FILE
  libraries = json.loads(meta.read_text()).get("libraries")
  missing = [k for k in ("upper", "walk", "squat") if not libraries or k not in libraries]
  if missing:
    raise ValueError(f"{meta}: field 'libraries' lacks {missing}; rebuild the dataset")
  return {name: Path(dataset) / rel for name, rel in libraries.items()}


class ExpertWindows:
  """Expert AMP inputs: random windows of `AMP_WINDOW` consecutive frames of one M_l library,
  never across a clip boundary, as (batch, window, D) tensors on `device`."""

  def __init__(
    self, library: str | Path, window: int = AMP_WINDOW, device: str | torch.device = "cpu"
  ) -> None:
    lib = LowerBodyLibrary(library)
    starts = lib.window_starts(window)
    if len(starts) == 0:
      raise ValueError(f"{library}: no clip has {window} frames for an AMP window")
    self.kind = lib.kind
    self.window = window
    self.device = torch.device(device)
    self.frames = torch.as_tensor(np.ascontiguousarray(lib.stacked()), device=self.device)
    self.starts = torch.as_tensor(starts, device=self.device)
    self._offsets = torch.arange(window, device=self.device)

  @property
  def feature_dim(self) -> int:
    return self.frames.shape[1]

  def sample(self, batch: int, generator: torch.Generator | None = None) -> torch.Tensor:
    pick = torch.randint(0, len(self.starts), (batch,), device=self.device, generator=generator)
    index = self.starts[pick][:, None] + self._offsets[None]
    return self.frames[index]
