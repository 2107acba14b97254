"""The installed `cwi` entry point."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from cwi.robots import get_robot


def _cwi(*args: str) -> subprocess.CompletedProcess[str]:
  exe = shutil.which("cwi")
  cmd = [exe, *args] if exe else [sys.executable, "-m", "cwi.cli", *args]
  return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def test_robots_show_json_matches_the_spec():
  result = _cwi("robots", "show", "oli", "--json")
  assert result.returncode == 0, result.stderr
  shown = json.loads(result.stdout)
  spec = get_robot("oli")
  assert shown["num_actions"] == 31
  assert shown["joint_groups"]["head"] == ["head_yaw_joint", "head_pitch_joint"]
  assert [j["name"] for j in shown["joints"]] == list(spec.joint_names)
  knee = next(j for j in shown["joints"] if j["name"] == "left_knee_joint")
  assert knee["stiffness"] == pytest.approx(spec.joint("left_knee_joint").stiffness)
  assert knee["effort_limit"] == 140.0 and knee["group"] == "lower"
  assert shown["upper_key_bodies"]["left_hand"] == "left_hand_manip"
  assert shown["command_ranges"]["base_height"] == [0.17, 0.9]
  assert shown["hand_frames"][1]["site"] == "right_hand_frame"


def test_robots_list_and_table():
  listed = _cwi("robots", "list")
  assert listed.returncode == 0 and "oli" in listed.stdout and "g1" in listed.stdout
  table = _cwi("robots", "show", "g1")
  assert table.returncode == 0
  assert "clipped to the feasible range" in table.stdout  # G1 cannot stand 0.9 m tall


def test_unknown_robot_is_a_clear_error():
  result = _cwi("robots", "show", "atlas")
  assert result.returncode == 2
  assert "unknown robot 'atlas'" in result.stderr and "oli, g1" in result.stderr
