"""Teleop latency: from a WebSocket message leaving the client to the changed joint target in
`cwi sim2sim --commands teleop` (target: <= 50 ms end to end with the default settings).

  python benchmarks/teleop_latency.py                        # trains + exports a throwaway student
  python benchmarks/teleop_latency.py --export runs/export   # an existing `cwi export` folder
  python benchmarks/teleop_latency.py --events 30 --out teleop_latency.json

The loop is sim2sim's own (`run_sim2sim`, paced to the wall clock as with a headset, default
settings: 50 Hz policy, the teleop server's default smoothing and rate limits). The client is a
separate process, as a browser is: it streams xr frames at a headset's 72 Hz over the WebSocket,
each stamped with its send time (time.monotonic(): one clock for all processes here; the
protocol's `t`), holds the dead-man, and every half second (with a random phase against the
policy's 20 ms period) steps one command group: the left hand 5 cm up, the head 0.1 rad to the
left, or the left stick half forward (and back, alternately). The benchmark wraps, without
changing them, the server's frame handler, the source's `command()` that the loop polls and the
ONNX session, and follows each step:

  queueing      send -> the server's handler starts on the frame (socket, event loop, backlog)
  parse         the handler: decode, validate, map to targets (under the server's lock)
  poll wait     targets ready -> the loop's next `command()` poll (the policy period is 20 ms)
  policy step   that poll -> the joint target set (observation, ONNX inference)
  smoothing     the first changed target -> the command at half / 90 % of the step (low pass,
                rate limits; these polls are policy steps, so the figure is a multiple of 20 ms)

End to end: `first_change` is send -> the first joint target computed from the changed command
(the policy's input has moved by the first step of the low pass); `half_step` / `step_90` are
send -> the joint target of the step at which the command covered half / 90 % of the step.
JSON goes to stdout (and `--out`); all figures in ms, median and p95 over the events.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import random
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*", category=FutureWarning)

TARGET_MS = 50.0
FRAME_HZ = 72.0
"""Meta Quest's default display rate: the page sends one xr frame per display frame."""
WARMUP_S = 2.0
"""Streaming before the first step: the calibration, and the policy loop running."""
EVENT_PERIOD_S = 0.5
"""Between two steps: longer than the slowest group takes to settle (the velocity's rate limit)."""
GROUPS = ("hands", "head", "velocity")
HAND_STEP_M = 0.05
HEAD_STEP_RAD = 0.1
STICK_STEP = 0.5


# The client (its own process; imports nothing of cwi, so it starts fast).


def xr_frame(hand_up: float, head_yaw: float, stick: float) -> dict:
  """The calibration pose (arms hanging, looking ahead, the page's scripted start), grips held,
  with the three groups' offsets."""
  grip = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
  identity = [0.0, 0.0, 0.0, 1.0]
  return {
    "v": 1,
    "type": "xr",
    "t": 0.0,
    "head": {
      "pos": [0.0, 1.65, 0.0],
      "quat": [0.0, math.sin(head_yaw / 2), 0.0, math.cos(head_yaw / 2)],
    },
    "left": {
      "pos": [-0.2, 0.8 + hand_up, -0.05],
      "quat": identity,
      "buttons": grip,
      "axes": [0.0, 0.0, 0.0, -stick],
    },
    "right": {
      "pos": [0.2, 0.8, -0.05],
      "quat": identity,
      "buttons": grip,
      "axes": [0.0, 0.0, 0.0, 0.0],
    },
  }


def run_client(url: str, events_per_group: int, seed: int) -> None:
  """Stream, step, and print the steps (group, send time of the first frame with it) as JSON."""
  from websockets.sync.client import connect

  rng = random.Random(seed)
  offsets = {"hands": 0.0, "head": 0.0, "velocity": 0.0}
  size = {"hands": HAND_STEP_M, "head": HEAD_STEP_RAD, "velocity": STICK_STEP}
  events = []
  with connect(url) as ws:
    ws.send(json.dumps({"v": 1, "type": "calibrate"}))
    start = time.monotonic()
    next_event = start + WARMUP_S
    frame = 0
    schedule = [GROUPS[k % len(GROUPS)] for k in range(events_per_group * len(GROUPS))]
    pending: str | None = None
    while True:
      now = time.monotonic()
      if now >= next_event:
        if not schedule:
          break
        pending = schedule.pop(0)
        offsets[pending] = size[pending] if offsets[pending] == 0.0 else 0.0
        next_event += EVENT_PERIOD_S + rng.uniform(0.0, 0.02)
      message = xr_frame(offsets["hands"], offsets["head"], offsets["velocity"])
      message["t"] = sent = time.monotonic()
      ws.send(json.dumps(message))
      if pending is not None:
        events.append({"group": pending, "sent": sent})
        pending = None
      frame += 1
      time.sleep(max(0.0, start + frame / FRAME_HZ - time.monotonic()))
    # Keep streaming the last pose a little: the last step settles before the run ends.
    print(json.dumps(events), flush=True)
    deadline = time.monotonic() + EVENT_PERIOD_S
    while time.monotonic() < deadline:
      message["t"] = time.monotonic()
      ws.send(json.dumps(message))
      time.sleep(1.0 / FRAME_HZ)


# The instrumented sim2sim.


class Recorder:
  """What the wrapped server handler, `command()` and ONNX session saw, on time.monotonic()."""

  def __init__(self) -> None:
    self.frames: dict[float, tuple[float, float]] = {}
    """Client send time (the frame's t) -> (handler start, handler end), fresh frames only."""
    self.polls: list[tuple[float, float, dict[str, list[float]], bool]] = []
    """(poll time, t_client of the last fresh frame seen, the command by group, hold)."""
    self.targets: list[float] = []
    """When each step's joint target was set (the ONNX session returned), one per poll."""


def instrument(sim, recorder: Recorder) -> None:
  server = sim.source
  on_frame = server._on_frame
  command = server.command
  run = sim.session.run

  def timed_frame(raw):
    start = time.monotonic()
    reply = on_frame(raw)
    end = time.monotonic()
    t = server._last_frame_t  # the handler's frame when it was fresh (the GIL-held handler)
    if math.isfinite(t) and t not in recorder.frames:
      recorder.frames[t] = (start, end)
    return reply

  def timed_command(t):
    now = time.monotonic()
    result = command(t)
    groups = {
      "hands": result.hand_keypoints.tolist(),
      "head": result.head.tolist(),
      "velocity": result.loco[:3].tolist(),
    }
    recorder.polls.append((now, result.extra["t_client"], groups, result.hold))
    return result

  def timed_run(*args, **kwargs):
    out = run(*args, **kwargs)
    recorder.targets.append(time.monotonic())
    return out

  server._on_frame = timed_frame
  server.command = timed_command

  class Session:  # onnxruntime's session does not take new attributes
    def __init__(self, session) -> None:
      self._session = session

    def run(self, *args, **kwargs):
      return timed_run(*args, **kwargs)

    def __getattr__(self, name):
      return getattr(self._session, name)

  sim.session = Session(sim.session)


def fraction(value: list[float], before: list[float], after: list[float]) -> float:
  """How far `value` has gone from `before` towards `after` (projected on the step)."""
  step = [b - a for a, b in zip(before, after, strict=True)]
  norm = sum(s * s for s in step)
  if norm == 0.0:
    return math.nan
  return sum((v - a) * s for v, a, s in zip(value, before, step, strict=True)) / norm


def analyse(events: list[dict], recorder: Recorder) -> tuple[dict, list[dict]]:
  polls, targets = recorder.polls, recorder.targets
  times = [p[0] for p in polls]
  rows = []
  for k, event in enumerate(events):
    sent, group = event["sent"], event["group"]
    handled = recorder.frames.get(sent)
    first = next((i for i, p in enumerate(polls) if p[1] >= sent), None)
    if handled is None or first is None or first == 0 or first >= len(targets):
      rows.append({"group": group, "missing": True})
      continue
    # The step's end: the last poll before the next step's frame (after the last step the
    # client streams one more period, then leaves).
    following = events[k + 1]["sent"] if k + 1 < len(events) else sent + EVENT_PERIOD_S
    last = max(first, max(i for i, p in enumerate(polls) if p[1] < following))
    before, after = polls[first - 1][2][group], polls[last][2][group]
    moved = [fraction(polls[i][2][group], before, after) for i in range(first, last + 1)]
    half = next((first + j for j, f in enumerate(moved) if f >= 0.5), None)
    ninety = next((first + j for j, f in enumerate(moved) if f >= 0.9), None)
    held = any(polls[i][3] for i in range(first - 1, last + 1))
    row = {
      "group": group,
      "queueing": handled[0] - sent,
      "parse": handled[1] - handled[0],
      "poll_wait": times[first] - handled[1],
      "policy_step": targets[first] - times[first],
      "first_change": targets[first] - sent,
      "first_fraction": moved[0],
      "held": held,
    }
    if half is not None and half < len(targets):
      row["smoothing_half"] = times[half] - times[first]
      row["half_step"] = targets[half] - sent
    if ninety is not None and ninety < len(targets):
      row["smoothing_90"] = times[ninety] - times[first]
      row["step_90"] = targets[ninety] - sent
    rows.append(row)
  return summarise(rows, polls), rows


def stats_ms(values: list[float]) -> dict:
  if not values:
    return {"n": 0}
  ordered = sorted(v * 1e3 for v in values)
  p95 = ordered[min(len(ordered) - 1, math.ceil(0.95 * len(ordered)) - 1)]
  return {
    "median": round(statistics.median(ordered), 2),
    "p95": round(p95, 2),
    "max": round(ordered[-1], 2),
    "n": len(ordered),
  }


def summarise(rows: list[dict], polls: list) -> dict:
  good = [r for r in rows if not r.get("missing") and not r["held"]]

  def of(key: str, group: str | None = None) -> dict:
    return stats_ms([r[key] for r in good if key in r and group in (None, r["group"])])

  periods = [b[0] - a[0] for a, b in itertools.pairwise(polls)]
  end_to_end = of("first_change")
  return {
    "events": len(rows),
    "measured": len(good),
    "missing_or_held": len(rows) - len(good),
    "stages_ms": {
      "queueing": of("queueing"),
      "parse_validate_map": of("parse"),
      "poll_wait": of("poll_wait"),
      "poll_period": stats_ms(periods),
      "policy_step": of("policy_step"),
      "smoothing_to_half": {g: of("smoothing_half", g) for g in GROUPS},
      "smoothing_to_90": {g: of("smoothing_90", g) for g in GROUPS},
      "first_step_fraction": {
        g: round(statistics.median([r["first_fraction"] for r in good if r["group"] == g]), 3)
        for g in GROUPS
        if any(r["group"] == g for r in good)
      },
    },
    "end_to_end_ms": {
      "first_change": end_to_end,
      "half_step": {g: of("half_step", g) for g in GROUPS},
      "step_90": {g: of("step_90", g) for g in GROUPS},
    },
    "target_ms": TARGET_MS,
    "first_change_meets_target": bool(end_to_end.get("p95", math.inf) <= TARGET_MS),
  }


def measure(export: Path, events_per_group: int, seed: int, tmp: Path) -> dict:
  import cwi.deploy.sim2sim as sim2sim

  recorder = Recorder()
  state: dict = {}

  class Instrumented(sim2sim.Sim2sim):
    """sim2sim's own class, its server and session wrapped once built; the client started."""

    def __init__(self, options) -> None:
      super().__init__(options)
      instrument(self, recorder)
      state["server"], state["dt"] = self.source, self.dt
      state["client"] = subprocess.Popen(
        [sys.executable, __file__, "--client", self.source.ws_url, "--events",
         str(events_per_group), "--seed", str(seed)],
        stdout=subprocess.PIPE,
        text=True,
      )  # fmt: skip

  duration = WARMUP_S + (EVENT_PERIOD_S + 0.02) * events_per_group * len(GROUPS) + 2.0
  options = sim2sim.Sim2simOptions(
    export=str(export),
    commands="teleop",
    teleop_port=0,
    duration_s=duration,
    continue_after_fall=True,
    quiet=True,
    log_file=str(tmp / "sim2sim.json"),
  )
  # run_sim2sim builds the Sim2sim by its module's name: the figures are of its own loop.
  original = sim2sim.Sim2sim
  sim2sim.Sim2sim = Instrumented
  try:
    summary = sim2sim.run_sim2sim(options, log=lambda _: None)
  finally:
    sim2sim.Sim2sim = original
  client = state["client"]
  out, _ = client.communicate(timeout=30)
  if client.returncode != 0 or not out.strip():
    raise RuntimeError(f"the client failed (exit {client.returncode})")
  events = json.loads(out.strip().splitlines()[0])
  result, _ = analyse(events, recorder)
  server_config = state["server"].config
  result["settings"] = {
    "frame_hz": FRAME_HZ,
    "policy_hz": round(1.0 / state["dt"], 1),
    "tau_s": server_config.tau,
    "max_rate": server_config.max_rate,
    "hold_timeout_s": server_config.hold_timeout_s,
    "steps": {"hands_m": HAND_STEP_M, "head_rad": HEAD_STEP_RAD, "stick": STICK_STEP},
    "counters": dict(state["server"].counters),
    "real_time_factor": summary.get("real_time_factor"),
  }
  return result


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--export", help="a `cwi export` folder (default: train a throwaway one)")
  parser.add_argument("--events", type=int, default=20, help="steps per command group")
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument("--out", help="write the figures as JSON here too")
  parser.add_argument("--client", metavar="WS_URL", help=argparse.SUPPRESS)
  args = parser.parse_args()
  if args.client:
    run_client(args.client, args.events, args.seed)
    return
  with tempfile.TemporaryDirectory() as tmp:
    if args.export:
      export = Path(args.export)
    else:
      from sim2sim_rtf import throwaway_export  # this folder is on sys.path[0] as a script

      export = throwaway_export(Path(tmp))
    result = measure(export, args.events, args.seed, Path(tmp))
  text = json.dumps(result, indent=2)
  print(text)
  if args.out:
    Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
  main()
