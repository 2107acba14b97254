"""Load any supported human-motion file as `HumanMotion` (BVH or AMASS npz)."""

from __future__ import annotations

from pathlib import Path

from cwi.motion.human import HumanMotion, MotionFormatError
from cwi.motion.presets import SkeletonMapping

MOTION_SUFFIXES = (".bvh", ".npz")


def load_human_motion(
  path: str | Path,
  mapping: SkeletonMapping | None = None,
  body_models: str | Path | None = None,
) -> HumanMotion:
  """BVH (skeleton preset detected unless `mapping` is given) or AMASS npz (smplx with
  `body_models`, else the approximate skeleton)."""
  path = Path(path)
  suffix = path.suffix.lower()
  if suffix == ".bvh":
    from cwi.motion.bvh import read_bvh
    from cwi.motion.presets import human_motion_from_bvh

    return human_motion_from_bvh(read_bvh(path), mapping)
  if suffix == ".npz":
    from cwi.motion.amass import read_amass

    return read_amass(path, body_models)
  raise MotionFormatError(
    f"{path}: unsupported file type '{path.suffix}'; expected {', '.join(MOTION_SUFFIXES)}"
  )
