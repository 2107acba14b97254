"""Decoupled motion libraries for CWI: M_u (upper body, every clip, base frame) and M_l (lower body,
curated walking and squatting clips, heading frame), their statistics report, and `build_dataset`
(what `cwi dataset build` runs).

Modules: `upper` (M_u, `UpperBodyLibrary`), `lower` (M_l manifests, `LowerBodyLibrary`, candidate
proposals), `report` (the paper's Fig. 3 picture and counts), and what they share: `clips`
(finding and loading a robot's clips), `library` (the feature writer, library folders, atomic folder
writes), `build` (`build_dataset`). This file is their public surface.

A built dataset folder:

    DIR/dataset.json         robot, clips folder, what was built, which clip files failed and why
    DIR/upper/               M_u (see cwi.datasets.upper)
    DIR/lower/walk/          M_l walking library (only with --walk)
    DIR/lower/squat/         M_l squatting library (only with --squat)
    DIR/report.png|json|txt  corpus distribution vs the command box, counts and durations

Every library folder has the same layout: one `.npy` per feature with all clips stacked along the
first axis, `clip_offsets.npy` (C+1,) int64 (clip c is frames [offsets[c], offsets[c+1])),
`clip_names.npy` (C,) str, `fps.npy` (C,) float32 and `manifest.json`.
"""

from __future__ import annotations

from cwi.datasets.build import DatasetBuildResult, build_dataset
from cwi.datasets.clips import (
  CLIP_SUFFIX,
  DATASET_FILE,
  MANIFEST_FILE,
  BaseMotion,
  ClipError,
  ClipFile,
  base_motion,
  find_clips,
  load_clip,
)
from cwi.datasets.library import FeatureWriter, Library, StackedClipsView, atomic_folder

__all__ = [
  "CLIP_SUFFIX",
  "DATASET_FILE",
  "MANIFEST_FILE",
  "BaseMotion",
  "ClipError",
  "ClipFile",
  "DatasetBuildResult",
  "FeatureWriter",
  "Library",
  "StackedClipsView",
  "atomic_folder",
  "base_motion",
  "build_dataset",
  "find_clips",
  "load_clip",
]
