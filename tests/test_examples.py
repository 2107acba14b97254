"""The committed example data: the 16 CMU clips unpack and load as human motion."""

from __future__ import annotations

import hashlib
import io
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from cwi.examples import CMU_ARCHIVE, CMU_README, cmu_clips, extract_cmu_clips
from tests.conftest import SHARED_DIR

EXPECTED = [
  "02_01", "02_05", "02_06", "02_07", "02_10", "05_02", "07_01", "07_04",
  "07_12", "08_07", "09_12", "13_26", "13_29", "16_15", "35_01", "49_09",
]  # fmt: skip


@pytest.fixture(scope="module")
def clips(tmp_path_factory: pytest.TempPathFactory) -> Path:
  return cmu_clips(tmp_path_factory.mktemp("cache"))


def test_archive_unpacks_to_the_16_clips_with_their_readme(clips: Path) -> None:
  assert [p.stem for p in sorted(clips.glob("*.bvh"))] == EXPECTED
  readme = (clips / "README.md").read_text()
  assert "obtained from mocap.cs.cmu.edu" in readme and "NSF EIA-0196217" in readme
  assert CMU_README.read_text() == readme


def test_second_call_reuses_the_cache(clips: Path) -> None:
  marker = clips / "02_01.bvh"
  before = marker.stat().st_mtime_ns
  assert cmu_clips(clips.parent) == clips
  assert marker.stat().st_mtime_ns == before
  assert not [p for p in clips.parent.iterdir() if p.name.startswith(".")]  # no temp left


def test_clips_are_byte_identical_to_the_shared_copies(clips: Path) -> None:
  shared = SHARED_DIR / "data" / "mocap" / "cmu_bvh"
  if not shared.is_dir():
    pytest.skip(f"reference data not found at {shared}")
  for name in EXPECTED:
    ours = hashlib.sha256((clips / f"{name}.bvh").read_bytes()).hexdigest()
    theirs = hashlib.sha256((shared / f"{name}.bvh").read_bytes()).hexdigest()
    assert ours == theirs, name


def test_every_clip_loads_as_human_motion(clips: Path) -> None:
  from cwi.motion.load import load_human_motion

  # The provenance table's frame counts (file | category | frames | ...) are what loads.
  rows = [r.split("|") for r in CMU_README.read_text().splitlines() if r.startswith("| ")]
  frames = {r[1].strip(): int(r[3]) for r in rows[1:] if r[1].strip().endswith(".bvh")}
  assert sorted(frames) == [f"{n}.bvh" for n in EXPECTED]
  for path in sorted(clips.glob("*.bvh")):
    motion = load_human_motion(path)
    assert motion.num_frames == frames[path.name], path.name
    assert motion.fps == pytest.approx(120, abs=0.01), path.name
    assert 0.4 < float(motion.position("pelvis")[:, 2].mean()) < 1.2, path.name


def test_motion_show_reads_an_example_clip(clips: Path) -> None:
  from cwi.cli import main

  assert main(["motion", "show", str(clips / "07_01.bvh")]) == 0


def test_python_m_prints_the_folder(clips: Path) -> None:
  env = {"CWI_CACHE_DIR": str(clips.parent), "PATH": "/usr/bin:/bin"}
  out = subprocess.run(
    [sys.executable, "-m", "cwi.examples"], env=env, capture_output=True, text=True, check=True
  )
  assert Path(out.stdout.strip()) == clips


def test_archive_with_a_path_outside_is_refused(tmp_path: Path) -> None:
  archive = tmp_path / "evil.tar.xz"
  with tarfile.open(archive, "w:xz") as tar:
    data = b"HIERARCHY\n"
    info = tarfile.TarInfo("../escape.bvh")
    info.size = len(data)
    tar.addfile(info, io.BytesIO(data))
  with pytest.raises(ValueError, match=r"evil\.tar\.xz.*only top-level \.bvh"):
    extract_cmu_clips(archive, tmp_path / "out")
  assert not (tmp_path / "escape.bvh").exists()


def test_archive_is_small() -> None:
  # The repository must stay small: the archive is about 4.9 MB (18 MB of BVH).
  assert CMU_ARCHIVE.stat().st_size < 5_500_000
