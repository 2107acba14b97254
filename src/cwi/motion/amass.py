"""AMASS reader: SMPL-H / SMPL-X parameter files (`poses`, `trans`, `betas`, ...) to `HumanMotion`.

An AMASS npz holds, per frame, the axis-angle pose of every body-model joint (`poses`: 156 values
for SMPL-H, 52 joints; 165 for SMPL-X, 55 joints; the first 22 joints are the body in both) and the
model translation (`trans`), plus the subject's shape (`betas`), `gender` and frame rate
(`mocap_framerate` in SMPL-H releases, `mocap_frame_rate` in SMPL-X ones).

Joint positions need the body model, whose files are licensed and must be supplied by the user
(`body_models`, read with `smplx`). Without them a built-in approximate skeleton is used (see
`APPROX_REST_JOINTS`) so a user can start without registering for SMPL; its joint positions are off
by centimetres (the subject's real proportions are not known); the joint rotations are exact.

Frames. The body-model template is Y up, facing +Z, left = +X, in a T-pose. The root joint rotates
about itself: the pelvis is at `trans + J_pelvis`, `J_pelvis` being the template's pelvis (about
0.2 m below the template origin), and the global orientation maps template axes to the AMASS world,
which is Z up. An upright AMASS subject therefore has a global orientation of Rx(+90 deg) (facing
-Y, left = +X) turned by its heading about world Z; a subject with `global_orient` =
rotvec(`TEMPLATE_TO_CANONICAL`) (120 deg about (1, 1, 1)) stands in the canonical rest frame
(facing +X, left = +Y) and gets identity rotations. Positions are used as they are (metres, Z up).
With C = `TEMPLATE_TO_CANONICAL` and G the global joint rotation: `rest_positions = C @ template
rest joints` and `rotations[t, j] = G[t, j] @ C.T`, so that
`rotations[t, j] @ (rest[child] - rest[j]) = positions[t, child] - positions[t, j]`.

Canonical joints: SMPL's spine1 is `spine`, spine3 is `chest`; spine2 has no canonical slot and is
folded into `spine` (its rotation is spine1's, swung so that the spine -> chest bone points where it
does; only that bone's length is not kept when spine2 bends). `toe` is SMPL's foot joint (ball of
the foot), `hand` the base of the middle finger; the hand joint carries the wrist's rotation (it is
rigidly attached to the wrist).
"""

from __future__ import annotations

import contextlib
import io
import zipfile
import zlib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from cwi.geometry import matrix_to_wxyz
from cwi.motion.human import (
  CANONICAL_JOINTS,
  FPS_RANGE,
  MAX_POSITION_M,
  HumanMotion,
  MotionFormatError,
  plausible_fps,
)
from cwi.motion.kinematics import chain_forward_kinematics

if TYPE_CHECKING:
  import smplx

SMPL_BODY_JOINTS = (
  "pelvis",
  "left_hip",
  "right_hip",
  "spine1",
  "left_knee",
  "right_knee",
  "spine2",
  "left_ankle",
  "right_ankle",
  "spine3",
  "left_foot",
  "right_foot",
  "neck",
  "left_collar",
  "right_collar",
  "head",
  "left_shoulder",
  "right_shoulder",
  "left_elbow",
  "right_elbow",
  "left_wrist",
  "right_wrist",
)
"""The 22 body joints shared by SMPL, SMPL-H and SMPL-X, in model order."""

SMPL_BODY_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)

# Our working skeleton: the 22 body joints plus one hand point per side, hanging from the wrists.
_LEFT_HAND, _RIGHT_HAND = 22, 23
_PARENTS = (*SMPL_BODY_PARENTS, 20, 21)
_SPINE1, _SPINE3 = 3, 9

_CANONICAL_SOURCE = {
  "pelvis": 0,
  "left_hip": 1,
  "right_hip": 2,
  "spine": _SPINE1,
  "left_knee": 4,
  "right_knee": 5,
  "left_ankle": 7,
  "right_ankle": 8,
  "chest": _SPINE3,
  "left_toe": 10,
  "right_toe": 11,
  "neck": 12,
  "left_collar": 13,
  "right_collar": 14,
  "head": 15,
  "left_shoulder": 16,
  "right_shoulder": 17,
  "left_elbow": 18,
  "right_elbow": 19,
  "left_wrist": 20,
  "right_wrist": 21,
  "left_hand": _LEFT_HAND,
  "right_hand": _RIGHT_HAND,
}
"""Canonical joint -> index in the working skeleton (every canonical joint is present)."""

TEMPLATE_TO_CANONICAL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""C: template axes (X left, Y up, Z forward) -> canonical axes (X forward, Y left, Z up)."""

# Per-side (left) approximate joint positions of a ~1.70 m adult in the template's T-pose: x to the
# left, height above the soles, z forward; written from ordinary anthropometric proportions (joint
# heights as fractions of stature, shoulder and hip widths, segment lengths), not from SMPL files.
_APPROX_FROM_FLOOR = {
  "pelvis": (0.0, 0.93, 0.0),
  "hip": (0.085, 0.85, 0.0),
  "spine1": (0.0, 1.04, -0.01),
  "knee": (0.10, 0.48, 0.01),
  "spine2": (0.0, 1.17, 0.0),
  "ankle": (0.11, 0.08, -0.03),
  "spine3": (0.0, 1.22, 0.01),
  "foot": (0.12, 0.02, 0.10),
  "neck": (0.0, 1.44, -0.02),
  "collar": (0.07, 1.36, 0.0),
  "head": (0.0, 1.53, 0.03),
  "shoulder": (0.17, 1.38, -0.01),
  "elbow": (0.44, 1.37, -0.02),
  "wrist": (0.69, 1.37, -0.01),
  "hand": (0.79, 1.36, 0.0),
}
# The template origin sits roughly 1.15 m above the soles (pelvis about 0.22 m below it); AMASS
# `trans` is relative to that origin, so the approximate pelvis lands near the real one.
_APPROX_ORIGIN_HEIGHT = 1.15


def _approx_rest_joints() -> np.ndarray:
  names = [*SMPL_BODY_JOINTS, "left_hand", "right_hand"]
  rest = np.empty((len(names), 3))
  for i, name in enumerate(names):
    side, _, part = name.partition("_")
    x, y, z = _APPROX_FROM_FLOOR[part if part else side]
    rest[i] = (-x if side == "right" else x, y - _APPROX_ORIGIN_HEIGHT, z)
  return rest


APPROX_REST_JOINTS = _approx_rest_joints()
"""(24, 3) approximate template-frame rest joints (22 SMPL body joints, left and right hand point)
of a ~1.70 m adult: an approximation written from anthropometry, off by centimetres for any real
subject; used when no body-model files are given."""

_POSE_WIDTHS = {156: "smplh", 165: "smplx"}
_HAND_POINT = {"smplh": (25, 40), "smplx": (28, 43)}
"""Model joint index of the left and right middle-finger base (middle1), our hand point."""
_HAND_POSE_START = {"smplh": 66, "smplx": 75}
_GENDERS = ("male", "female", "neutral")
_FRAME_RATE_KEYS = ("mocap_framerate", "mocap_frame_rate")
_CHUNK_FRAMES = 128
"""Frames per smplx forward pass: it skins the whole mesh (about 1 MB per frame for SMPL-X)."""


def read_amass(path: str | Path, body_models: str | Path | None = None) -> HumanMotion:
  """Read an AMASS npz clip into a validated `HumanMotion` (see the module docstring).

  `body_models` is a folder holding the licensed model files, laid out as smplx expects
  (`DIR/smplh/SMPLH_MALE.npz`, `DIR/smplx/SMPLX_NEUTRAL.npz`), or the folder holding the files
  themselves, or AMASS's own layout (`DIR/smplh/male/model.npz`). Without it the approximate
  skeleton is used. Raises `MotionFormatError` naming the file, the field and what was expected.
  """
  path = Path(path)
  fields = _load_fields(path)
  poses, trans, fps = _check_motion(path, fields)
  model_type = _POSE_WIDTHS[poses.shape[1]]
  gender = _check_gender(path, fields.get("gender"), required=body_models is not None)
  betas = _check_betas(path, fields.get("betas"), required=body_models is not None)

  global_rotations = _global_rotations(poses)
  if body_models is None:
    rest = APPROX_REST_JOINTS
    # Offsets from the parent; the root rotates about itself, so the pelvis is at trans + rest[0].
    offsets = rest - rest[[max(p, 0) for p in _PARENTS]]
    translations = np.repeat(offsets[None], len(poses), axis=0)
    translations[:, 0] = trans + rest[0]
    positions, _ = chain_forward_kinematics(_PARENTS, translations, _local_rotations(poses))
    body_model, betas_used = "approximate", 0
  else:
    model_file = _find_model_file(path, Path(body_models), model_type, gender)
    positions, rest, betas_used = _smplx_joints(model_file, model_type, gender, poses, trans, betas)
    body_model = str(model_file)

  rotations = _fold_spine2(global_rotations, positions, rest)
  names = CANONICAL_JOINTS
  index = [_CANONICAL_SOURCE[n] for n in names]
  c = TEMPLATE_TO_CANONICAL
  motion = HumanMotion(
    fps=fps,
    joint_names=names,
    positions=positions[:, index].astype(float),
    rotations=matrix_to_wxyz(rotations[:, index] @ c.T),
    rest_positions=rest[index] @ c.T,
    source={
      "path": str(path),
      "name": path.stem,
      "format": "amass",
      "model_type": model_type,
      "body_model": body_model,
      "gender": gender,
      "num_betas": betas_used,
      "source_fps": fps,
    },
  )
  return motion.validate()


def _local_rotations(poses: np.ndarray) -> np.ndarray:
  """(T, 24, 3, 3) local rotations of the working skeleton: the 22 body axis-angles, hands fixed."""
  t = len(poses)
  local = np.tile(np.eye(3), (t, len(_PARENTS), 1, 1))
  body = poses[:, : 3 * len(SMPL_BODY_JOINTS)].reshape(-1, 3)
  local[:, : len(SMPL_BODY_JOINTS)] = Rotation.from_rotvec(body).as_matrix().reshape(t, -1, 3, 3)
  return local


def _global_rotations(poses: np.ndarray) -> np.ndarray:
  """(T, 24, 3, 3) global rotations in the AMASS world (the hand points carry the wrist's)."""
  zero = np.zeros((len(_PARENTS), 3))
  _, rotations = chain_forward_kinematics(_PARENTS, zero, _local_rotations(poses))
  return rotations


def _fold_spine2(rotations: np.ndarray, positions: np.ndarray, rest: np.ndarray) -> np.ndarray:
  """Swing spine1's rotation so that the spine1 -> spine3 bone, which spans the dropped spine2,
  points where it does in the posed body (the other canonical bones are single SMPL bones). Its
  length shrinks a little when spine2 bends; no rotation can reproduce that."""
  before = np.einsum("tab,b->ta", rotations[:, _SPINE1], rest[_SPINE3] - rest[_SPINE1])
  after = positions[:, _SPINE3] - positions[:, _SPINE1]
  axis = np.cross(before, after)
  sin = np.linalg.norm(axis, axis=-1)
  angle = np.arctan2(sin, np.einsum("ta,ta->t", before, after))
  unit = np.where(sin[:, None] > 1e-12, axis / np.maximum(sin, 1e-12)[:, None], 0.0)
  rotvec = unit * angle[:, None]
  folded = rotations.copy()
  folded[:, _SPINE1] = Rotation.from_rotvec(rotvec).as_matrix() @ rotations[:, _SPINE1]
  return folded


def _load_fields(path: Path) -> dict[str, np.ndarray]:
  """The arrays the reader uses, read eagerly so that a damaged member fails here, named."""
  unreadable = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error)
  try:
    # No pickles: AMASS stores only plain arrays, and a pickle can run code.
    archive = np.load(path, allow_pickle=False)
  except FileNotFoundError:
    raise MotionFormatError(f"{path}: file not found") from None
  except unreadable as err:
    raise MotionFormatError(
      f"{path}: cannot read it as an npz archive (truncated, damaged or another format): {err}"
    ) from err
  if not isinstance(archive, np.lib.npyio.NpzFile):
    raise MotionFormatError(f"{path}: a single .npy array, expected an npz archive of named arrays")
  fields = {}
  with archive:
    for key in ("poses", "trans", "betas", "gender", *_FRAME_RATE_KEYS):
      if key not in archive.files:
        continue
      try:
        fields[key] = archive[key]
      except unreadable as err:
        raise MotionFormatError(f"{path}: {key}: cannot read the array ({err})") from err
  return fields


def _check_motion(
  path: Path, fields: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, float]:
  """`poses` (T, 156 | 165), `trans` (T, 3) and the frame rate, checked."""
  if "poses" not in fields:
    raise MotionFormatError(
      f"{path}: poses: missing; expected an AMASS motion file with per-frame poses (shape-only "
      f"files such as shape.npz hold no motion)"
    )
  poses = _float_array(path, "poses", fields["poses"])
  if poses.ndim != 2 or poses.shape[1] not in _POSE_WIDTHS:
    raise MotionFormatError(
      f"{path}: poses: shape {poses.shape}, expected (frames, 156) for SMPL-H or (frames, 165) "
      f"for SMPL-X"
    )
  if len(poses) < 2:
    raise MotionFormatError(f"{path}: poses: {len(poses)} frames, expected at least 2")
  if "trans" not in fields:
    raise MotionFormatError(f"{path}: trans: missing; expected ({len(poses)}, 3) translations")
  trans = _float_array(path, "trans", fields["trans"])
  if trans.shape != (len(poses), 3):
    raise MotionFormatError(
      f"{path}: trans: shape {trans.shape}, expected ({len(poses)}, 3) to match poses"
    )
  key = next((k for k in _FRAME_RATE_KEYS if k in fields), None)
  if key is None:
    raise MotionFormatError(
      f"{path}: mocap_framerate: missing; expected the frame rate as 'mocap_framerate' (SMPL-H) "
      f"or 'mocap_frame_rate' (SMPL-X)"
    )
  rate = _float_array(path, key, fields[key])
  if rate.size != 1 or not rate.reshape(-1)[0] > 0:
    raise MotionFormatError(f"{path}: {key}: {rate.tolist()}, expected one positive number")
  fps = float(rate.reshape(-1)[0])
  if not plausible_fps(fps):
    raise MotionFormatError(
      f"{path}: {key}: {fps:g}, expected {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} frames per second"
    )
  largest = float(np.abs(trans).max())
  if largest > MAX_POSITION_M:
    raise MotionFormatError(
      f"{path}: trans: values up to {largest:.3g} m, expected within {MAX_POSITION_M:g} m of the "
      f"origin"
    )
  return poses, trans, fps


def _float_array(path: Path, key: str, value: np.ndarray) -> np.ndarray:
  try:
    array = np.asarray(value, dtype=float)
  except (TypeError, ValueError):
    raise MotionFormatError(f"{path}: {key}: dtype {value.dtype}, expected numbers") from None
  if not np.all(np.isfinite(array)):
    raise MotionFormatError(f"{path}: {key}: contains NaN or infinite values")
  return array


def _check_gender(path: Path, value: np.ndarray | None, required: bool) -> str:
  if value is None:
    if required:
      raise MotionFormatError(
        f"{path}: gender: missing; expected one of {', '.join(_GENDERS)} to pick the body model"
      )
    return "unknown"
  item = value.item() if value.size == 1 else None
  text = item.decode("utf-8", "replace") if isinstance(item, bytes) else item
  gender = text.strip().lower() if isinstance(text, str) else None
  if gender not in _GENDERS:
    raise MotionFormatError(f"{path}: gender: {value.tolist()!r}, expected one of {_GENDERS}")
  return gender


def _check_betas(path: Path, value: np.ndarray | None, required: bool) -> np.ndarray:
  if value is None:
    if required:
      raise MotionFormatError(f"{path}: betas: missing; expected the subject's shape coefficients")
    return np.zeros(0)
  betas = _float_array(path, "betas", value)
  if betas.ndim > 2 or (betas.ndim == 2 and betas.shape[0] != 1) or betas.size == 0:
    raise MotionFormatError(f"{path}: betas: shape {betas.shape}, expected (n,) with n >= 1")
  return betas.reshape(-1)


def _find_model_file(path: Path, body_models: Path, model_type: str, gender: str) -> Path:
  name = f"{model_type.upper()}_{gender.upper()}.npz"
  candidates = (
    body_models / model_type / name,
    body_models / name,
    body_models / model_type / gender / "model.npz",
  )
  for candidate in candidates:
    if candidate.is_file():
      return candidate
  raise MotionFormatError(
    f"{path}: gender: no {model_type.upper()} body model for '{gender}' in {body_models}; looked "
    f"for {', '.join(str(c) for c in candidates)}"
  )


def _smplx_joints(
  model_file: Path,
  model_type: str,
  gender: str,
  poses: np.ndarray,
  trans: np.ndarray,
  betas: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int]:
  """World joints (T, 24, 3) from smplx, template rest joints (24, 3), number of betas used."""
  # Imported here: torch is slow to import and only the body-model path needs it.
  import smplx
  import torch

  model_class = {"smplh": smplx.SMPLH, "smplx": smplx.SMPLX}[model_type]
  try:
    # smplx prints a warning about models with few shape components; we handle that below.
    with contextlib.redirect_stdout(io.StringIO()):
      # The class, not smplx.create: create infers the type from the file name, which fails on
      # AMASS's `model.npz`. Hand poses in AMASS are absolute, hence flat_hand_mean.
      model = model_class(
        str(model_file),
        gender=gender,
        ext="npz",
        use_pca=False,
        flat_hand_mean=True,
        num_betas=len(betas),
      )
  except Exception as err:  # smplx raises whatever its loading hits (assert, KeyError, ...)
    raise MotionFormatError(
      f"{model_file}: cannot load it as a {model_type} body model: {err!r}"
    ) from err
  parents = tuple(int(p) for p in model.parents[: len(SMPL_BODY_PARENTS)])
  if parents[1:] != SMPL_BODY_PARENTS[1:]:
    raise MotionFormatError(
      f"{model_file}: kintree_table: body parents {parents}, expected {SMPL_BODY_PARENTS}"
    )
  num_betas = _use_all_smplh_betas(model, model_file, model_type, len(betas))
  hand_points = list(_HAND_POINT[model_type])
  body = list(range(len(SMPL_BODY_JOINTS)))
  shape = torch.tensor(betas[:num_betas], dtype=torch.float32)[None]

  def joints(pose: np.ndarray, transl: np.ndarray) -> np.ndarray:
    n = len(pose)
    p = torch.tensor(pose, dtype=torch.float32)
    hands = _HAND_POSE_START[model_type]
    kwargs = {
      "betas": shape.expand(n, -1),
      "global_orient": p[:, :3],
      "body_pose": p[:, 3:66],
      "left_hand_pose": p[:, hands : hands + 45],
      "right_hand_pose": p[:, hands + 45 : hands + 90],
      "transl": torch.tensor(transl, dtype=torch.float32),
    }
    if model_type == "smplx":
      kwargs |= {
        "jaw_pose": p[:, 66:69],
        "leye_pose": p[:, 69:72],
        "reye_pose": p[:, 72:75],
        "expression": torch.zeros(n, model.num_expression_coeffs),
      }
    with torch.no_grad():
      out = model(**kwargs, return_verts=False).joints
    return out[:, body + hand_points].double().numpy()

  rest = joints(np.zeros((1, poses.shape[1])), np.zeros((1, 3)))[0]
  chunks = [
    joints(poses[s : s + _CHUNK_FRAMES], trans[s : s + _CHUNK_FRAMES])
    for s in range(0, len(poses), _CHUNK_FRAMES)
  ]
  return np.concatenate(chunks), rest, num_betas


def _use_all_smplh_betas(model: smplx.SMPLH, model_file: Path, model_type: str, wanted: int) -> int:
  """Number of betas the model uses, after giving SMPL-H back the shape components smplx dropped.

  smplx keeps only 10 shape components of a model with fewer than 300; AMASS's SMPL-H models have
  16 and AMASS fits 16 betas. (In SMPL-X files with fewer than 300 the columns after the 10th are
  expressions, so 10 is right there.)
  """
  import torch

  if model_type != "smplh":
    return int(model.num_betas)
  with np.load(model_file, allow_pickle=True) as data:
    shapedirs = np.asarray(data["shapedirs"], dtype=np.float32)
  n = min(wanted, shapedirs.shape[-1])
  if n > model.num_betas:
    model.shapedirs = torch.tensor(shapedirs[:, :, :n])
    model._num_betas = n
  return int(model.num_betas)
