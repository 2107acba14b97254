"""Load any supported human-motion file as `HumanMotion` (BVH or AMASS npz)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cwi.motion.human import HumanMotion, MotionFormatError
from cwi.motion.presets import SkeletonMapping

MOTION_SUFFIXES = (".bvh", ".npz")


def load_human_motion(
  path: str | Path,
  mapping: SkeletonMapping | None = None,
  body_models: str | Path | None = None,
) -> HumanMotion:
  """BVH (skeleton preset detected unless `mapping` is given), a `HumanMotion` npz (written by
  `HumanMotion.save`, e.g. `cwi motion synth`) or an AMASS npz (smplx with `body_models`, else
  the approximate skeleton)."""
  path = Path(path)
  suffix = path.suffix.lower()
  if suffix == ".bvh":
    from cwi.motion.bvh import read_bvh
    from cwi.motion.presets import human_motion_from_bvh

    return human_motion_from_bvh(read_bvh(path), mapping)
  if suffix == ".npz":
    from cwi.motion.amass import read_amass
    from cwi.motion.human import read_human_motion

    saved = _saved_human_motion(path)
    return read_human_motion(path, saved) if saved is not None else read_amass(path, body_models)
  raise MotionFormatError(
    f"{path}: unsupported file type '{path.suffix}'; expected {', '.join(MOTION_SUFFIXES)}"
  )


def _saved_human_motion(path: Path) -> dict[str, np.ndarray] | None:
  """The arrays of a `HumanMotion.save` file, or None for any other npz (AMASS, or unreadable:
  the AMASS reader then reports what is wrong with it)."""
  try:
    with np.load(path, allow_pickle=False) as archive:
      if "human_motion_format" not in archive.files:
        return None
      return {k: archive[k] for k in archive.files}
  except Exception:
    return None
