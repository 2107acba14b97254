"""benchmarks/teleop_latency.py's bookkeeping on made-up records with known timings: each stage
and the end-to-end figures come out as built, a step seen while holding is left out, and the
client's frames pass the server's validation (the benchmark's sim2sim run is not a test: it
needs an export and a minute of wall clock)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from cwi.deploy.teleop.messages import XrFrame, parse_message

sys.path.insert(0, str(Path(__file__).parents[2] / "benchmarks"))
import teleop_latency as bench

PERIOD = 0.02


def synthetic_run(held_from: float = float("inf")) -> tuple[list[dict], bench.Recorder]:
  """One hands step sent at t = 1.003: queued 1 ms, handled in 0.5 ms; polls every 20 ms from
  t = 0.9 (the first to see it at 1.02), each target set 1 ms after its poll; the command moves
  0.3, 0.6, 0.9, 1.0 of the step on the polls that see it."""
  recorder = bench.Recorder()
  sent = 1.003
  recorder.frames[sent] = (sent + 0.001, sent + 0.0015)
  progress = [0.3, 0.6, 0.9, 1.0] + [1.0] * 20
  k = 0
  for i in range(30):
    now = 0.9 + PERIOD * i
    seen = sent if now >= 1.02 - 1e-9 else 0.5
    value = 0.0 if seen != sent else progress[k]
    k += seen == sent
    groups = {"hands": [value, 2 * value], "head": [0.0], "velocity": [0.0, 0.0, 0.0]}
    recorder.polls.append((now, seen, groups, now >= held_from))
    recorder.targets.append(now + 0.001)
  return [{"group": "hands", "sent": sent}], recorder


def test_stages_and_end_to_end_come_out_as_built():
  events, recorder = synthetic_run()
  summary, rows = bench.analyse(events, recorder)
  (row,) = rows
  assert row["queueing"] == pytest.approx(0.001)
  assert row["parse"] == pytest.approx(0.0005)
  assert row["poll_wait"] == pytest.approx(1.02 - 1.0045)
  assert row["policy_step"] == pytest.approx(0.001)
  assert row["first_change"] == pytest.approx(1.021 - 1.003)
  assert row["first_fraction"] == pytest.approx(0.3)
  assert row["smoothing_half"] == pytest.approx(PERIOD)  # 0.6 on the second poll
  assert row["half_step"] == pytest.approx(1.041 - 1.003)
  assert row["smoothing_90"] == pytest.approx(2 * PERIOD)
  assert row["step_90"] == pytest.approx(1.061 - 1.003)
  assert summary["measured"] == 1
  assert summary["end_to_end_ms"]["first_change"]["median"] == pytest.approx(18.0)
  assert summary["stages_ms"]["poll_period"]["median"] == pytest.approx(20.0)
  assert summary["first_change_meets_target"]


def test_a_step_seen_while_holding_is_left_out():
  events, recorder = synthetic_run(held_from=1.05)
  summary, _ = bench.analyse(events, recorder)
  assert summary["measured"] == 0 and summary["missing_or_held"] == 1
  assert summary["end_to_end_ms"]["first_change"] == {"n": 0}
  assert not summary["first_change_meets_target"]


def test_the_clients_frames_are_valid_messages():
  frame = bench.xr_frame(bench.HAND_STEP_M, bench.HEAD_STEP_RAD, bench.STICK_STEP)
  frame["t"] = 12.5
  message = parse_message(json.dumps(frame))
  assert isinstance(message, XrFrame) and message.left is not None
  assert message.left.stick == (0.0, -bench.STICK_STEP)
