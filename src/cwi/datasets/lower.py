"""M_l: the lower-body AMP libraries (walking, squatting), from clips chosen in a YAML manifest.

The paper curates about ten expert-quality clips per class, one AMP discriminator each, because the
raw corpus is unbalanced across speeds and heights (Sec. III-B, Fig. 3). A manifest:

    kind: walk            # optional; must match --walk/--squat when given
    robot: oli            # optional; must match the build's robot when given
    clips:
      - {name: 07_01, start_s: 0.5, end_s: 2.0}
      - {name: CMU/08/08_02}          # no range: the whole clip
      - {name: 16_11, note: "free text, ignored"}

`name` is a clip's path under the clips folder without `.npz`, or just its file name when that is
unique. `start_s`/`end_s` are optional; the window is frames round(start_s fps) to
round(end_s fps), both included, and must lie within the clip and hold at least AMP_WINDOW frames.
The YAML is read with every scalar as text, so `07_01` stays a name (plain YAML would read it as
the octal number 449).

Per frame the library stores the paper's m_l, in the heading frame (the yaw-only frame at the base
origin), float32 (the libraries are small, ~10 clips):

  feature        shape    meaning
  base_lin_vel   (2,)     base (v_x, v_y) in the heading frame (m/s)
  yaw_rate       (1,)     base yaw rate (rad/s)
  base_height    (1,)     base origin height above the ground z = 0 (m)
  joint_pos      (12,)    lower joint angles in RobotSpec.lower_joints order (rad)
  joint_vel      (12,)    their velocities (rad/s)
  body_pos       (6, 3)   K_l link origins (hip, knee, ankle; left then right) relative to the base
  body_rot6d     (6, 6)   K_l link orientations, first then second column of Rz(yaw)^T R_link
  base_rot6d     (6,)     base orientation, first then second column of Rz(yaw)^T R_base
  base_ang_vel   (3,)     base angular velocity in the heading frame (rad/s)
  base_lin_vel_z (1,)     world-vertical base velocity (m/s)

Every feature is unchanged by turning or moving a whole clip on the ground (tested). The first
seven (LOWER_STATE_FEATURES, `cwi.features.lower_body_state`) stacked in this order make a frame an
82-vector (`LowerBodyLibrary.stacked`); the discriminator's input is AMP_WINDOW consecutive frames
of one clip (`window_starts`). The last three (RESET_FEATURES, `cwi.features.base_reset_state`)
are reset-only: with the base height, planar velocity and joints they set the robot to a frame at
an episode start (`LowerBodyLibrary.reset_frames`), and never enter the discriminator.

Format version 2 added the reset features. Version-1 libraries still open; their `reset_frames`
gives an upright base with a warning (rebuild for exact resets).

`propose_candidates` ranks windows of the corpus by base-velocity and base-height statistics (the
best of each clip, optionally more that do not overlap; walks forward, or in any direction) and
writes a manifest proposal to edit by hand.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import yaml

from cwi.datasets.clips import (
  MANIFEST_FILE,
  BaseMotion,
  ClipError,
  ClipFile,
  base_motion,
  find_clips,
  load_clip,
)
from cwi.datasets.library import FeatureWriter, Library, StackedClipsView, atomic_folder
from cwi.features import LOWER_STATE_FEATURES, RESET_FEATURES
from cwi.files import write_file_atomic
from cwi.retarget.clip import RobotClip

if TYPE_CHECKING:
  from cwi.robots.spec import RobotSpec

LOWER_FORMAT = "cwi.lower_body_library"
LOWER_VERSION = 2
"""Format version written; 1 (no RESET_FEATURES) is still read."""
LOWER_FEATURES = LOWER_STATE_FEATURES
UPRIGHT_ROT6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
"""The identity rotation as a 6-D rotation: the base orientation a version-1 library resets to."""
AMP_WINDOW = 4
"""Frames per discriminator input (tau_t = s_{t-3:t} in the paper)."""
Kind = Literal["walk", "squat"]
KINDS: tuple[Kind, ...] = ("walk", "squat")

MANIFEST_KEYS = {"kind", "robot", "clips", "notes"}
ENTRY_KEYS = {"name", "start_s", "end_s", "note"}


class ManifestError(ValueError):
  """A manifest that cannot be used; the message names the file, the entry and what was expected."""


@dataclass(frozen=True)
class ManifestEntry:
  index: int
  name: str
  start_s: float | None
  end_s: float | None
  note: str | None

  @property
  def label(self) -> str:
    return f"clips[{self.index}] (name '{self.name}')"


@dataclass(frozen=True)
class LowerManifest:
  path: Path
  kind: Kind | None
  robot: str | None
  entries: tuple[ManifestEntry, ...]


def _seconds(raw: Any, key: str, where: str) -> float | None:
  if raw is None or (isinstance(raw, str) and raw.strip().lower() in ("", "~", "null")):
    return None
  try:
    value = float(raw)
  except (TypeError, ValueError):
    raise ManifestError(f"{where}: {key}: '{raw}' is not a number of seconds") from None
  if not math.isfinite(value):
    raise ManifestError(f"{where}: {key}: {value} is not a finite number of seconds")
  return value


def read_manifest(path: str | Path) -> LowerManifest:
  """Parse and check the structure of a lower-body manifest (names are checked later)."""
  path = Path(path)
  if not path.is_file():
    raise FileNotFoundError(f"{path}: manifest not found")
  try:
    # BaseLoader keeps every scalar as text (no objects built, and `07_01` stays a name).
    data = yaml.load(path.read_text(), Loader=yaml.BaseLoader)
  except yaml.YAMLError as err:
    raise ManifestError(f"{path}: not valid YAML: {err}") from err
  if not isinstance(data, dict) or "clips" not in data:
    raise ManifestError(f"{path}: expected a mapping with a 'clips' list")
  unknown = set(data) - MANIFEST_KEYS
  if unknown:
    raise ManifestError(f"{path}: unknown keys {sorted(unknown)}; expected {sorted(MANIFEST_KEYS)}")
  kind = data.get("kind")
  if kind is not None and kind not in KINDS:
    raise ManifestError(f"{path}: kind: '{kind}', expected one of {list(KINDS)}")
  clips = data["clips"]
  if not isinstance(clips, list) or not clips:
    raise ManifestError(f"{path}: clips: expected a non-empty list of {{name, start_s, end_s}}")
  entries = []
  for i, raw in enumerate(clips):
    if isinstance(raw, str):
      raw = {"name": raw}
    if not isinstance(raw, dict) or not str(raw.get("name", "")).strip():
      raise ManifestError(f"{path}: clips[{i}]: expected a mapping with a 'name', got {raw!r}")
    name = str(raw["name"]).strip().removesuffix(".npz")
    where = f"{path}: clips[{i}] (name '{name}')"
    unknown = set(raw) - ENTRY_KEYS
    if unknown:
      raise ManifestError(f"{where}: unknown keys {sorted(unknown)}; expected {sorted(ENTRY_KEYS)}")
    note = raw.get("note")
    entries.append(
      ManifestEntry(
        i,
        name,
        _seconds(raw.get("start_s"), "start_s", where),
        _seconds(raw.get("end_s"), "end_s", where),
        str(note) if note is not None else None,
      )
    )
  return LowerManifest(path, kind, data.get("robot"), tuple(entries))


def resolve_clip(entry: ManifestEntry, clips: Sequence[ClipFile], manifest: Path) -> ClipFile:
  """The clip an entry names: exact relative name, else the one clip with that file name."""
  exact = [c for c in clips if c.name == entry.name]
  if exact:
    return exact[0]
  by_stem = [c for c in clips if c.name.rsplit("/", 1)[-1] == entry.name]
  if len(by_stem) == 1:
    return by_stem[0]
  where = f"{manifest}: {entry.label}"
  if by_stem:
    names = ", ".join(c.name for c in by_stem[:5])
    raise ManifestError(
      f"{where}: ambiguous, {len(by_stem)} clips have that name ({names}); "
      "expected the path under the clips folder"
    )
  example = f" (names look like '{clips[0].name}')" if clips else ""
  raise ManifestError(
    f"{where}: no such clip among the {len(clips)} clips of the clips folder{example}; expected a "
    "clip's path under the clips folder without .npz, or its unique file name"
  )


def frame_range(
  entry: ManifestEntry, num_frames: int, fps: float, manifest: Path
) -> tuple[int, int]:
  """[start, stop) frames of an entry's window; ManifestError when it is not inside the clip."""
  duration = (num_frames - 1) / fps
  start_s = 0.0 if entry.start_s is None else entry.start_s
  end_s = duration if entry.end_s is None else entry.end_s
  # Half a frame of slack: end_s written as the clip's length in seconds must be accepted.
  if start_s < 0 or end_s > duration + 0.5 / fps or start_s >= end_s:
    raise ManifestError(
      f"{manifest}: {entry.label}: window start_s {start_s:g} to end_s {end_s:g} s is not inside "
      f"the clip ({num_frames} frames at {fps:g} Hz, 0 to {duration:.3f} s); expected "
      f"0 <= start_s < end_s <= {duration:.3f}"
    )
  start = round(start_s * fps)
  stop = min(round(end_s * fps) + 1, num_frames)
  if stop - start < AMP_WINDOW:
    raise ManifestError(
      f"{manifest}: {entry.label}: window of {stop - start} frames, expected at least "
      f"{AMP_WINDOW} (one AMP window, {(AMP_WINDOW - 1) / fps:.3f} s)"
    )
  return start, stop


@dataclass(frozen=True)
class LowerLayout:
  robot: str
  base_body: str
  joints: tuple[str, ...]
  key_roles: tuple[str, ...]
  key_bodies: tuple[str, ...]

  @staticmethod
  def from_spec(spec: RobotSpec) -> LowerLayout:
    from cwi.robots.spec import LOWER_KEY_ROLES

    return LowerLayout(
      spec.name,
      spec.base_body,
      tuple(spec.lower_joints),
      LOWER_KEY_ROLES,
      tuple(spec.lower_key_bodies[r] for r in LOWER_KEY_ROLES),
    )

  @property
  def bodies(self) -> tuple[str, ...]:
    return (self.base_body, *self.key_bodies)

  def feature_shapes(self) -> dict[str, tuple[int, ...]]:
    k = len(self.key_bodies)
    return {
      "base_lin_vel": (2,),
      "yaw_rate": (1,),
      "base_height": (1,),
      "joint_pos": (len(self.joints),),
      "joint_vel": (len(self.joints),),
      "body_pos": (k, 3),
      "body_rot6d": (k, 6),
      "base_rot6d": (6,),
      "base_ang_vel": (3,),
      "base_lin_vel_z": (1,),
    }

  def stacked_slices(self) -> dict[str, slice]:
    """Where each AMP feature sits in one stacked frame (`LOWER_STATE_FEATURES` order, the
    discriminator input; the reset-only features are not in it)."""
    shapes = self.feature_shapes()
    out, offset = {}, 0
    for name in LOWER_STATE_FEATURES:
      size = math.prod(shapes[name])
      out[name] = slice(offset, offset + size)
      offset += size
    return out


def lower_features(clip: RobotClip, layout: LowerLayout) -> dict[str, np.ndarray]:
  """m_l of every frame of a clip, float64, heading frame: `cwi.features.lower_body_state`, the
  same function the environment applies to the policy's rollouts, plus the reset-only
  `cwi.features.base_reset_state`."""
  import torch

  from cwi.features import base_reset_state, lower_body_state

  def t(array: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(array, dtype=np.float64))

  b = clip.body_index(layout.base_body)
  keys = [clip.body_index(n) for n in layout.key_bodies]
  cols = clip.joint_columns(layout.joints)
  state = lower_body_state(
    t(clip.body_pos_w[:, b]),
    t(clip.body_rot_w[:, b]),
    t(clip.body_lin_vel_w[:, b]),
    t(clip.body_ang_vel_w[:, b]),
    t(clip.joint_pos[:, cols]),
    t(clip.joint_vel[:, cols]),
    t(clip.body_pos_w[:, keys]),
    t(clip.body_rot_w[:, keys]),
  )
  reset = base_reset_state(
    t(clip.body_rot_w[:, b]), t(clip.body_ang_vel_w[:, b]), t(clip.body_lin_vel_w[:, b])
  )
  return {name: value.numpy() for name, value in {**state, **reset}.items()}


@dataclass(frozen=True)
class LowerPlanItem:
  entry: ManifestEntry
  clip: RobotClip
  start: int
  stop: int

  @property
  def library_name(self) -> str:
    return f"{self.clip.name}[{self.start}:{self.stop}]"


@dataclass(frozen=True)
class LowerPlan:
  manifest: LowerManifest
  kind: Kind
  items: tuple[LowerPlanItem, ...]


def plan_lower_library(
  manifest: str | Path, clips: Sequence[ClipFile], robot: str | RobotSpec, kind: Kind
) -> LowerPlan:
  """Check a manifest against the clips (names, robot, frame ranges) and load its clips.

  Everything that can be wrong with a manifest is found here, before any library is written."""
  spec = _spec(robot)
  parsed = read_manifest(manifest)
  path = parsed.path
  if parsed.kind is not None and parsed.kind != kind:
    raise ManifestError(f"{path}: kind: '{parsed.kind}', but it was given as the {kind} manifest")
  if parsed.robot is not None and parsed.robot != spec.name:
    raise ManifestError(f"{path}: robot: '{parsed.robot}', but the build is for '{spec.name}'")
  layout = LowerLayout.from_spec(spec)
  items, seen, loaded = [], set(), {}
  for entry in parsed.entries:
    clip = resolve_clip(entry, clips, path)
    if clip.name not in loaded:
      try:
        loaded[clip.name] = load_clip(clip, spec.name, layout.joints, layout.bodies)
      except ClipError as err:
        raise ManifestError(f"{path}: {entry.label}: the clip file cannot be used: {err}") from err
    data = loaded[clip.name]
    start, stop = frame_range(entry, data.num_frames, data.fps, path)
    if (clip.name, start, stop) in seen:
      raise ManifestError(f"{path}: {entry.label}: the same clip and window is listed twice")
    seen.add((clip.name, start, stop))
    items.append(LowerPlanItem(entry, data, start, stop))
  return LowerPlan(parsed, kind, tuple(items))


@dataclass
class LowerBuildResult:
  path: Path
  kind: Kind
  num_clips: int
  num_frames: int
  manifest: dict[str, Any]


def build_lower_library(
  plan: LowerPlan, robot: str | RobotSpec, out: str | Path, log: Callable[[str], None] = print
) -> LowerBuildResult:
  """Write one M_l library (the windows of a checked plan) into `out`, atomically."""
  spec = _spec(robot)
  layout = LowerLayout.from_spec(spec)
  shapes = layout.feature_shapes()
  entries = []
  with atomic_folder(out) as tmp:
    writer = FeatureWriter(tmp, shapes, np.dtype(np.float32))
    try:
      for item in plan.items:
        features = lower_features(item.clip, layout)
        window = {k: v[item.start : item.stop] for k, v in features.items()}
        writer.append(item.library_name, item.clip.fps, window)
        entries.append(
          {
            "name": item.library_name,
            "clip": item.clip.name,
            "file": str(item.clip.path),
            "frames": [item.start, item.stop],
            "start_s": item.start / item.clip.fps,
            "end_s": (item.stop - 1) / item.clip.fps,
            "fps": item.clip.fps,
            "synthetic": item.clip.synthetic,
            "note": item.entry.note,
          }
        )
    except BaseException:
      writer.close()
      raise
    stacked = layout.stacked_slices()
    layout_slices = {name: [cols.start, cols.stop] for name, cols in stacked.items()}
    manifest = writer.finish(
      {
        "format": LOWER_FORMAT,
        "version": LOWER_VERSION,
        "kind": plan.kind,
        "robot": spec.name,
        "source_manifest": str(plan.manifest.path.resolve()),
        "base_body": layout.base_body,
        "joint_names": list(layout.joints),
        "key_bodies": dict(zip(layout.key_roles, layout.key_bodies, strict=True)),
        "frame": "heading: yaw-only frame at the base origin",
        "rotation": "6d: first then second column of Rz(yaw)^T R (link or base)",
        "stacked_layout": layout_slices,
        "stacked_size": max(cols.stop for cols in stacked.values()),
        "amp_window": AMP_WINDOW,
        "clips": entries,
      }
    )
  frames = manifest["num_frames"]
  seconds = sum((e["frames"][1] - e["frames"][0]) / e["fps"] for e in entries)
  clips = f"{len(entries)} clip" + ("" if len(entries) == 1 else "s")
  log(f"M_l {plan.kind}: {clips}, {frames} frames ({seconds:.1f} s)")
  return LowerBuildResult(Path(out), plan.kind, len(entries), frames, manifest)


class LowerBodyLibrary(StackedClipsView):
  """One M_l library (walk or squat), loaded into memory (it is small) or memory-mapped.

  Reads format versions 1 and 2; `has_reset_features` tells whether RESET_FEATURES are stored."""

  def __init__(self, path: str | Path, mmap: bool = False) -> None:
    lib = Library.open(path, LOWER_FORMAT)
    self.path = Path(path)
    self.manifest = lib.manifest
    self.version = int(lib.manifest.get("version", 1))
    if self.version not in (1, LOWER_VERSION):
      raise ValueError(
        f"{self.path / MANIFEST_FILE}: version {self.version}, expected 1 or {LOWER_VERSION} "
        "(a newer version needs a newer cwi)"
      )
    missing = [f for f in RESET_FEATURES if f not in lib.manifest["features"]]
    if self.version == LOWER_VERSION and missing:
      raise ValueError(
        f"{self.path / MANIFEST_FILE}: version {self.version} but features lack {missing}"
      )
    self.has_reset_features = self.version >= 2
    self.kind: Kind = lib.manifest["kind"]
    self.clip_names = lib.clip_names
    self.clip_offsets = lib.clip_offsets
    self.fps = lib.fps
    self._data = {f: lib.load_feature(f, mmap) for f in lib.manifest["features"]}
    self._warned_v1 = False

  def clip(self, c: int) -> dict[str, np.ndarray]:
    window = slice(int(self.clip_offsets[c]), int(self.clip_offsets[c + 1]))
    return {n: a[window] for n, a in self._data.items()}

  @property
  def feature_slices(self) -> dict[str, slice]:
    """Where each feature sits in a `stacked` frame vector."""
    return {n: slice(a, b) for n, (a, b) in self.manifest["stacked_layout"].items()}

  def stacked(self) -> np.ndarray:
    """(N, D) float32: every frame's AMP features (LOWER_STATE_FEATURES, in that order)
    flattened and concatenated; the reset-only features are left out."""
    n = self.num_frames
    return np.concatenate(
      [np.asarray(self._data[f]).reshape(n, -1) for f in LOWER_STATE_FEATURES], axis=1
    )

  def reset_frames(self, index: np.ndarray) -> dict[str, np.ndarray]:
    """What setting a robot to the frames `index` (n,) (global frame indices) needs, float32:
    `base_height` (n,), `base_rot6d` (n, 6) and `base_ang_vel` (n, 3) in the heading frame,
    `base_lin_vel` (n, 3) (heading-frame v_x, v_y, then world v_z), `joint_pos` / `joint_vel`
    (n, J). A version-1 library has no base orientation: it gives an upright base with only the
    yaw rate as angular velocity and no vertical velocity, and warns once."""
    index = np.asarray(index, dtype=np.int64).reshape(-1)
    if index.size and (index.min() < 0 or index.max() >= self.num_frames):
      raise IndexError(
        f"{self.path}: frame indices {index.min()}..{index.max()} outside 0..{self.num_frames - 1}"
      )

    def get(name: str) -> np.ndarray:
      return np.asarray(self._data[name][index], dtype=np.float32)

    n = len(index)
    if self.has_reset_features:
      rot6d, ang_vel, vel_z = get("base_rot6d"), get("base_ang_vel"), get("base_lin_vel_z")
    else:
      if not self._warned_v1:
        warnings.warn(
          f"{self.path}: M_l library format version 1 has no base orientation or angular "
          "velocity; resetting to an upright base (rebuild the dataset for exact resets)",
          stacklevel=2,
        )
        self._warned_v1 = True
      rot6d = np.tile(np.asarray(UPRIGHT_ROT6D, dtype=np.float32), (n, 1))
      ang_vel = np.zeros((n, 3), dtype=np.float32)
      ang_vel[:, 2] = get("yaw_rate")[:, 0]
      vel_z = np.zeros((n, 1), dtype=np.float32)
    return {
      "base_height": get("base_height")[:, 0],
      "base_rot6d": rot6d,
      "base_lin_vel": np.concatenate([get("base_lin_vel"), vel_z], axis=1),
      "base_ang_vel": ang_vel,
      "joint_pos": get("joint_pos"),
      "joint_vel": get("joint_vel"),
    }

  def window_starts(self, length: int = AMP_WINDOW) -> np.ndarray:
    """Global start frames s such that frames s .. s + length - 1 all belong to one clip."""
    starts = [
      np.arange(a, b - length + 1)
      for a, b in zip(self.clip_offsets[:-1], self.clip_offsets[1:], strict=True)
    ]
    return np.concatenate(starts).astype(np.int64) if starts else np.zeros(0, dtype=np.int64)


# ----------------------------------------------------------------------------------------------
# Proposing candidates

# What a good window looks like (paper: steady walking; squats with a large height change while
# standing in place). Scores are "higher is better"; `passes` tells whether a window meets them.
WALK_SPEED = (0.3, 1.2)
"""Mean walking speed (m/s): of v_x when walking forward, of |(v_x, v_y)| in any direction."""
WALK_MAX_SPEED_STD = 0.25
WALK_MAX_HEIGHT_STD = 0.03
SQUAT_MIN_HEIGHT_RANGE = 0.15
SQUAT_MAX_PLANAR_SPEED = 0.15
WalkDirection = Literal["forward", "any"]
WALK_DIRECTIONS: tuple[WalkDirection, ...] = ("forward", "any")
"""Which walks are good: forward only (the default), or steady walking in any planar direction
(backward, sideways, diagonal: a library that covers a command box with v_x < 0 and v_y != 0)."""


@dataclass(frozen=True)
class Candidate:
  name: str
  start_s: float
  end_s: float
  score: float
  passes: bool
  synthetic: bool
  stats: dict[str, float]

  def note(self) -> str:
    s = self.stats
    verdict = "passes" if self.passes else "fails the criteria"
    tag = " [synthetic]" if self.synthetic else ""
    return (
      f"score {self.score:+.3f}, {verdict}; v_x {s['vx_mean']:+.2f}+-{s['vx_std']:.2f} m/s, "
      f"v_y {s['vy_mean']:+.2f}+-{s['vy_std']:.2f}, |yaw rate| {s['yaw_abs']:.2f} rad/s, base "
      f"height {s['h_mean']:.3f}+-{s['h_std']:.3f} m (range {s['h_range']:.3f}){tag}"
    )


@dataclass
class Proposal:
  kind: Kind
  robot: str
  candidates: list[Candidate]
  """The best windows of every usable clip (`per_clip` at most, the first always), best first."""
  failures: list[tuple[str, str]] = field(default_factory=list)
  per_clip: int = 1
  direction: WalkDirection = "forward"


def _window_stats(height: np.ndarray, lin_vel: np.ndarray, yaw: np.ndarray, width: int):
  """Statistics of every window of `width` frames (arrays of one value per window start)."""
  view = np.lib.stride_tricks.sliding_window_view
  vx, vy = view(lin_vel[:, 0], width), view(lin_vel[:, 1], width)
  h, w = view(height, width), view(yaw, width)
  return {
    "vx_mean": vx.mean(-1),
    "vx_std": vx.std(-1),
    "vy_mean": vy.mean(-1),
    "vy_std": vy.std(-1),
    "vy_abs": np.abs(vy.mean(-1)),
    "vxy_cov": ((vx - vx.mean(-1, keepdims=True)) * (vy - vy.mean(-1, keepdims=True))).mean(-1),
    "yaw_abs": np.abs(w.mean(-1)),
    "planar_speed": np.hypot(vx, vy).mean(-1),
    "h_mean": h.mean(-1),
    "h_std": h.std(-1),
    "h_range": h.max(-1) - h.min(-1),
  }


def _scores(
  kind: Kind, s: dict[str, np.ndarray], direction: WalkDirection = "forward"
) -> tuple[np.ndarray, np.ndarray]:
  if kind == "walk":
    if direction == "forward":
      speed, spread, sideways = s["vx_mean"], s["vx_std"], s["vy_abs"]
    else:
      # The mean velocity's length, and the spread of the velocity along it: a gait's sway across
      # the direction of travel is part of the gait (std 0.16-0.27 m/s in v_y for CMU's forward
      # walks), not unsteadiness, in whatever direction the walk goes.
      speed = np.hypot(s["vx_mean"], s["vy_mean"])
      ux, uy = s["vx_mean"] / np.maximum(speed, 1e-9), s["vy_mean"] / np.maximum(speed, 1e-9)
      variance = ux**2 * s["vx_std"] ** 2 + 2 * ux * uy * s["vxy_cov"] + uy**2 * s["vy_std"] ** 2
      spread, sideways = np.sqrt(np.maximum(variance, 0.0)), 0.0
    gap = np.maximum(0.0, WALK_SPEED[0] - speed) + np.maximum(0.0, speed - WALK_SPEED[1])
    score = -(4.0 * gap + spread + 3.0 * s["h_std"] + sideways + 0.3 * s["yaw_abs"])
    passes = (gap == 0) & (spread <= WALK_MAX_SPEED_STD) & (s["h_std"] <= WALK_MAX_HEIGHT_STD)
  else:
    score = s["h_range"] - 2.0 * s["planar_speed"] - 0.3 * s["yaw_abs"]
    passes = (s["h_range"] >= SQUAT_MIN_HEIGHT_RANGE) & (
      s["planar_speed"] <= SQUAT_MAX_PLANAR_SPEED
    )
  return score, passes


def window_candidates(
  name: str,
  motion: BaseMotion,
  fps: float,
  kind: Kind,
  window_s: float,
  hop_s: float,
  count: int = 1,
  direction: WalkDirection = "forward",
  synthetic: bool = False,
) -> list[Candidate]:
  """A clip's best windows of `window_s` seconds (the whole clip if shorter), on a `hop_s` grid:
  the best one, then up to `count - 1` more that meet the criteria and overlap none taken, best
  first (a long clip can hold several gaits: CMU 09_12 walks forward, turns, then backward)."""
  num_frames = len(motion.height)
  width = min(num_frames, max(AMP_WINDOW, round(window_s * fps) + 1))
  stats = _window_stats(motion.height, motion.lin_vel, motion.yaw_rate, width)
  hop = max(1, round(hop_s * fps))
  starts = np.arange(0, num_frames - width + 1, hop)
  score, passes = _scores(kind, {k: v[starts] for k, v in stats.items()}, direction)
  taken: list[Candidate] = []
  taken_starts: list[int] = []
  for i in np.argsort(-score, kind="stable"):  # ties: the earlier window
    if len(taken) == count:
      break
    start = int(starts[i])
    if taken and (not passes[i] or any(abs(start - t) < width for t in taken_starts)):
      continue
    taken_starts.append(start)
    taken.append(
      Candidate(
        name=name,
        start_s=round(start / fps, 3),
        end_s=round((start + width - 1) / fps, 3),
        score=float(score[i]),
        passes=bool(passes[i]),
        synthetic=synthetic,
        stats={k: float(v[start]) for k, v in stats.items()},
      )
    )
  return taken


def propose_candidates(
  clips_dir: str | Path,
  kind: Kind,
  robot: str | RobotSpec,
  out: str | Path | None = None,
  window_s: float = 4.0,
  hop_s: float = 0.5,
  top: int = 10,
  log: Callable[[str], None] = print,
  per_clip: int = 1,
  direction: WalkDirection = "forward",
) -> Proposal:
  """Rank the best windows of every clip for `kind` (`per_clip` at most per clip) and, with `out`,
  write the `top` of them as a manifest proposal (each entry's note says why). Unusable clip files
  are skipped and listed. `direction` ("forward" or "any") applies to walks only."""
  if kind not in KINDS:
    raise ValueError(f"kind must be one of {list(KINDS)}, got {kind!r}")
  if direction not in WALK_DIRECTIONS:
    raise ValueError(f"direction must be one of {list(WALK_DIRECTIONS)}, got {direction!r}")
  if kind != "walk" and direction != "forward":
    raise ValueError(f"direction '{direction}' applies to walk proposals only, not to {kind}")
  for label, value in (("window_s", window_s), ("hop_s", hop_s)):
    if not (math.isfinite(value) and value > 0):
      raise ValueError(f"{label} must be a positive number of seconds, got {value}")
  for label, count in (("top", top), ("per_clip", per_clip)):
    if count < 1:
      raise ValueError(f"{label} must be at least 1, got {count}")
  spec = _spec(robot)
  clips = find_clips(clips_dir)
  if not clips:
    raise FileNotFoundError(f"{clips_dir}: no .npz clip files")
  candidates, failures = [], []
  for clip in clips:
    try:
      loaded = load_clip(clip, spec.name, (), (spec.base_body,), min_frames=AMP_WINDOW)
    except ClipError as err:
      failures.append((str(clip.path), str(err)))
      log(f"skipped: {err}")
      continue
    motion = base_motion(loaded, spec.base_body)
    candidates += window_candidates(
      loaded.name, motion, loaded.fps, kind, window_s, hop_s, per_clip, direction, loaded.synthetic
    )
  candidates.sort(key=lambda c: (-c.score, c.name, c.start_s))
  proposal = Proposal(kind, spec.name, candidates, failures, per_clip, direction)
  if out is not None:
    write_proposal(proposal, out, clips_dir, top)
  return proposal


def write_proposal(proposal: Proposal, out: str | Path, clips_dir: str | Path, top: int) -> Path:
  """The passing candidates among the `top` as manifest entries; the others as comments, so the
  file builds as it is and a reviewer still sees what was left out and why."""
  chosen = proposal.candidates[:top]
  passing = [c for c in chosen if c.passes]
  windows = (
    "best window of each clip"
    if proposal.per_clip == 1
    else f"up to {proposal.per_clip} non-overlapping windows of each clip"
  )
  if proposal.direction == "any":
    windows += ", walking in any direction"
  body = {
    "kind": proposal.kind,
    "robot": proposal.robot,
    "clips": [
      {"name": c.name, "start_s": c.start_s, "end_s": c.end_s, "note": c.note()} for c in passing
    ],
  }
  header = (
    f"# Proposed {proposal.kind} clips for {proposal.robot} from {Path(clips_dir).resolve()}\n"
    f"# ({windows}, ranked by base velocity and height statistics; "
    f"{len(passing)} of {len(chosen)} meet the criteria).\n"
    f"# Review, edit, then: cwi dataset build CLIPS_DIR --{proposal.kind} THIS_FILE ...\n"
  )
  rejected = "".join(
    f"# not taken: {c.name} [{c.start_s:g}, {c.end_s:g}] s: {c.note()}\n"
    for c in chosen
    if not c.passes
  )
  text = header + yaml.safe_dump(body, sort_keys=False, width=100) + rejected
  return write_file_atomic(out, text)


def _spec(robot: str | RobotSpec) -> RobotSpec:
  from cwi.robots import get_robot

  return get_robot(robot) if isinstance(robot, str) else robot
