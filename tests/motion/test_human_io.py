"""HumanMotion npz files (`HumanMotion.save`, `cwi motion synth`) and `cwi motion show`."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cwi.cli import main
from cwi.motion.human import MotionFormatError
from cwi.motion.load import load_human_motion
from cwi.motion.synthetic import squat


def test_save_and_load_round_trip(tmp_path: Path) -> None:
  motion = squat(duration_s=2.0, seed=3)
  path = motion.save(tmp_path / "squat.npz")
  loaded = load_human_motion(path)
  assert loaded.joint_names == motion.joint_names and loaded.fps == motion.fps
  np.testing.assert_allclose(loaded.positions, motion.positions, atol=1e-6)
  np.testing.assert_allclose(loaded.rotations, motion.rotations, atol=1e-6)
  assert loaded.source["format"] == "synthetic" and loaded.source["path"] == str(path)


def test_newer_format_version_is_refused(tmp_path: Path) -> None:
  path = squat(duration_s=1.0).save(tmp_path / "a.npz")
  with np.load(path) as archive:
    arrays = dict(archive)
  arrays["human_motion_format"] = np.array(99)
  np.savez(path, **arrays)
  with pytest.raises(MotionFormatError, match="human_motion_format"):
    load_human_motion(path)


def test_cli_synth_then_show(tmp_path: Path, capsys) -> None:
  assert (
    main(["motion", "synth", str(tmp_path), "--walks", "1", "--squats", "1", "--upper", "0"]) == 0
  )
  files = sorted(tmp_path.glob("*.npz"))
  assert [f.name for f in files] == ["synthetic_squat_000.npz", "synthetic_walk_000.npz"]
  capsys.readouterr()
  assert main(["motion", "show", str(files[1])]) == 0
  shown = capsys.readouterr().out
  assert "format: synthetic" in shown and "pelvis height" in shown


def test_cli_show_reports_a_bad_file(tmp_path: Path, capsys) -> None:
  bad = tmp_path / "bad.bvh"
  bad.write_text("HIERARCHY\nROOT Hips\n{\n")
  assert main(["motion", "show", str(bad)]) == 1
  assert str(bad) in capsys.readouterr().err


def test_validate_refuses_implausible_frame_rates_and_positions() -> None:
  motion = squat(duration_s=1.0)
  with pytest.raises(MotionFormatError, match=r"fps: 1e\+09, expected 1 to 2000"):
    replace(motion, fps=1e9).validate()
  with pytest.raises(MotionFormatError, match=r"fps: 0.5, expected 1 to 2000"):
    replace(motion, fps=0.5).validate()
  with pytest.raises(MotionFormatError, match=r"positions: values up to 1e\+200 m"):
    replace(motion, positions=motion.positions + 1e200).validate()
  replace(motion, fps=2000.0).validate()
