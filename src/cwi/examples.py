"""The project's example data: sixteen CMU motion-capture clips (BVH), shipped compressed.

`cmu_clips()` unpacks `cwi/data/cmu_bvh.tar.xz` once into a cache folder and returns it, so the
clips go straight to `cwi retarget`, `cwi motion show` or `load_human_motion`. Provenance, licence
and the CMU acknowledgement: `cwi/data/cmu_bvh.README.md`. `python -m cwi.examples` prints the
folder (for the shell: `cwi retarget "$(python -m cwi.examples)" --robot oli --out oli_clips`).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tarfile
import tempfile
from pathlib import Path

DATA_DIR = Path(__file__).parent / "data"
CMU_ARCHIVE = DATA_DIR / "cmu_bvh.tar.xz"
CMU_README = DATA_DIR / "cmu_bvh.README.md"
CMU_CLIP_COUNT = 16
MIXED_SCRIPT = DATA_DIR / "commands" / "mixed_60s.yaml"
"""The mixed 60 s command script: stand, neck, walk, turn, lower the base, step back, sideways."""
SHIPPED_POLICIES = DATA_DIR / "policies"
"""`<robot>/`: the trained student we ship (`cwi export` output, plus provenance.json)."""
CACHE_ENV = "CWI_CACHE_DIR"
"""Where extracted example data goes; default ~/.cache/cwi."""


def cache_dir() -> Path:
  return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "cwi")


def _digest(path: Path) -> str:
  return hashlib.sha256(path.read_bytes()).hexdigest()[:12]


def _bvh_files(folder: Path) -> list[Path]:
  return sorted(folder.glob("*.bvh"))


def extract_cmu_clips(archive: Path, dest: Path) -> list[Path]:
  """Unpack `archive` (a tar.xz of BVH files only) into `dest`; returns the BVH files."""
  if not archive.is_file():
    raise FileNotFoundError(f"{archive}: the example-data archive is missing")
  with tarfile.open(archive, "r:xz") as tar:
    members = tar.getmembers()
    # Only plain .bvh files at the top level: nothing may land outside `dest`.
    bad = [m.name for m in members if not m.isfile() or "/" in m.name or m.name.startswith(".")]
    bad += [m.name for m in members if not m.name.endswith(".bvh")]
    if bad:
      raise ValueError(f"{archive}: expected only top-level .bvh files, found {sorted(set(bad))}")
    dest.mkdir(parents=True, exist_ok=True)
    for member in members:
      source = tar.extractfile(member)
      assert source is not None  # a regular file, checked above
      with source, open(dest / member.name, "wb") as out:
        shutil.copyfileobj(source, out)
  return _bvh_files(dest)


def cmu_clips(cache: str | Path | None = None) -> Path:
  """The folder of the 16 example CMU BVH clips, unpacked on first use under `cache` (default
  `$CWI_CACHE_DIR` or ~/.cache/cwi) in a folder named after the archive's hash, so a changed
  archive is unpacked afresh. Unpacked into a temporary folder and renamed: a reader never sees
  half of it."""
  root = Path(cache) if cache is not None else cache_dir()
  folder = root / f"cmu_bvh-{_digest(CMU_ARCHIVE)}"
  if len(_bvh_files(folder)) == CMU_CLIP_COUNT:
    return folder
  root.mkdir(parents=True, exist_ok=True)
  tmp = Path(tempfile.mkdtemp(dir=root, prefix=".cmu_bvh-", suffix=".tmp"))
  try:
    files = extract_cmu_clips(CMU_ARCHIVE, tmp)
    if len(files) != CMU_CLIP_COUNT:
      raise ValueError(
        f"{CMU_ARCHIVE}: expected {CMU_CLIP_COUNT} .bvh files, the archive holds {len(files)}"
      )
    shutil.copyfile(CMU_README, tmp / "README.md")
    try:
      tmp.rename(folder)
    except OSError:
      # Another process unpacked it first (the target exists and is not empty): use theirs.
      if len(_bvh_files(folder)) != CMU_CLIP_COUNT:
        raise
  finally:
    shutil.rmtree(tmp, ignore_errors=True)
  return folder


def shipped_policy(robot: str = "oli") -> Path:
  """The export folder of the trained `robot` student shipped with the project (what `cwi sim2sim`
  and `cwi teleop` use when given no export); FileNotFoundError names what is shipped otherwise."""
  folder = SHIPPED_POLICIES / robot
  if not (folder / "policy.json").is_file():
    shipped = sorted(p.parent.name for p in SHIPPED_POLICIES.glob("*/policy.json"))
    raise FileNotFoundError(
      f"{folder}: no shipped policy for robot '{robot}' (shipped: {', '.join(shipped) or 'none'});"
      " give an export folder (`cwi export`)"
    )
  return folder


if __name__ == "__main__":
  print(cmu_clips())
  sys.exit(0)
