"""The student's observation in numpy, from a plain MuJoCo `MjData`: the one place a deploy
program (sim2sim, a robot's control loop) gets its observation code from.

It ports the terms of `cwi.tasks.env_cfg` (mjlab's functions) one by one and lays them out as the
export's `policy.json` says (terms in order, each its `history` frames, oldest first):

  base_ang_vel       the IMU gyro sensor (mjlab `builtin_sensor`)
  projected_gravity  world -z in the root body's frame (mjlab uses the root body's xquat)
  joint_pos          q - q0 in `joints` order
  joint_vel          qd (the default joint velocity is 0)
  last_action        the policy's previous raw output a (before the action latency)
  hand_keypoints, loco_command, head_command: the `DeployCommand`

mjlab's pipeline per term is compute -> noise -> delay -> history, and its history buffer fills
every slot with the first frame after a reset; `Observation` does the same. Noise and delay are
put on the sensor terms only (`SENSOR_TERMS`, as `cwi.env.randomization` does in training).
The caller must have run `mj_forward` (or `mj_step` then `mj_forward`) on the state it reads,
as mjlab calls `sim.forward()` right before it computes observations.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from cwi.deploy.commands import HAND_KEYPOINTS_SIZE, DeployCommand
from cwi.deploy.policy_file import SENSOR_TERMS, V1_SENSOR_NOISE, ObservationTerm, PolicyFile
from cwi.geometry import wxyz_to_matrix

COMMAND_TERMS: tuple[str, ...] = ("hand_keypoints", "loco_command", "head_command")
SUPPORTED_TERMS: tuple[str, ...] = (*SENSOR_TERMS, "last_action", *COMMAND_TERMS)
DEFAULT_GYRO_SENSOR = "robot/imu_ang_vel"

NoiseKind = Literal["off", "uniform", "gaussian"]


def term_layouts(policy: PolicyFile) -> tuple[ObservationTerm, ...]:
  """The observation terms of a policy (consecutive, sizes adding up: `PolicyFile` checked it),
  refused when one cannot be computed on a deployed robot."""
  for i, term in enumerate(policy.observation.terms):
    if term.name not in SUPPORTED_TERMS:
      raise ValueError(
        f"observation.terms[{i}]: term '{term.name}' is not available on a deployed robot "
        f"(supported: {', '.join(SUPPORTED_TERMS)}); export a student policy"
      )
  return policy.observation.terms


class Fifo:
  """A fixed latency of `lag` pushes: `push(x)` returns what was pushed `lag` pushes ago. The
  first push fills the queue with its value (mjlab's delay buffers backfill after a reset)."""

  def __init__(self, lag: int) -> None:
    if lag < 0:
      raise ValueError(f"latency must be >= 0 steps, got {lag}")
    self.lag = lag
    self._queue: deque = deque(maxlen=lag + 1)

  def reset(self) -> None:
    self._queue.clear()

  def push(self, x):
    if not self._queue:
      self._queue.extend([x] * (self.lag + 1))
    else:
      self._queue.append(x)
    return self._queue[0]


class RobotIndex:
  """Where a model keeps what the student reads, by the names of a `policy.json`; the robot's
  names may carry mjlab's entity prefix ("robot/", the exported scene) or not (a user's MJCF)."""

  def __init__(self, model: mujoco.MjModel, policy: PolicyFile, source: str = "") -> None:
    where = f"{source}: " if source else ""
    names = [j.name for j in policy.joints]
    self.prefix = next(
      (p for p in ("", "robot/") if _id(model, mujoco.mjtObj.mjOBJ_JOINT, p + names[0]) >= 0), ""
    )
    jids = []
    for name in names:
      jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, self.prefix + name)
      if jid < 0:
        raise ValueError(f"{where}the model has no joint '{name}' (policy.json joints)")
      jids.append(jid)
    self.joint_ids = np.array(jids)
    self.qpos_adr = model.jnt_qposadr[self.joint_ids]
    self.dof_adr = model.jnt_dofadr[self.joint_ids]
    self.q0 = np.array([j.q0 for j in policy.joints], dtype=np.float64)
    base = policy.base_body
    self.base_body = _id(model, mujoco.mjtObj.mjOBJ_BODY, self.prefix + base)
    if self.base_body < 0:
      raise ValueError(f"{where}the model has no base body '{base}' (policy.json base_body)")
    free = [j for j in range(model.njnt) if model.jnt_bodyid[j] == self.base_body]
    if not free or model.jnt_type[free[0]] != mujoco.mjtJoint.mjJNT_FREE:
      raise ValueError(f"{where}base body '{base}' has no free joint (a floating base)")
    self.base_qpos_adr = int(model.jnt_qposadr[free[0]])
    self.base_dof_adr = int(model.jnt_dofadr[free[0]])
    gyro = policy.observation.term("base_ang_vel")
    sensor = (gyro.sensor if gyro else None) or DEFAULT_GYRO_SENSOR
    sid = _id(model, mujoco.mjtObj.mjOBJ_SENSOR, sensor)
    if sid < 0:  # The name without mjlab's prefix, as in the robot's own MJCF.
      sid = _id(model, mujoco.mjtObj.mjOBJ_SENSOR, self.prefix + sensor.removeprefix("robot/"))
    if sid < 0 or model.sensor_type[sid] != mujoco.mjtSensor.mjSENS_GYRO:
      raise ValueError(f"{where}the model has no gyro sensor '{sensor}' (base_ang_vel)")
    self.gyro_adr = int(model.sensor_adr[sid])
    self.hand_sites, offsets = [], []
    for f in policy.hand_frames:
      site = _id(model, mujoco.mjtObj.mjOBJ_SITE, self.prefix + f.site)
      if site < 0:
        raise ValueError(f"{where}the model has no hand site '{f.site}' (hand_frames)")
      self.hand_sites.append(site)
      offsets.append(f.keypoint_offsets)
    self.hand_offsets = np.asarray(offsets, dtype=np.float64).reshape(-1, 3, 3)

  def base_rot(self, data: mujoco.MjData) -> np.ndarray:
    return wxyz_to_matrix(data.xquat[self.base_body])

  def hand_keypoints(self, data: mujoco.MjData) -> np.ndarray:
    """(18,) the hands' keypoint triples in the base frame (`cwi.env.mdp.hand_keypoints_b`)."""
    rot_t = self.base_rot(data).T
    points = []
    for site, offsets in zip(self.hand_sites, self.hand_offsets, strict=True):
      site_rot = data.site_xmat[site].reshape(3, 3)
      world = data.site_xpos[site] + offsets @ site_rot.T
      points.append((world - data.xpos[self.base_body]) @ rot_t.T)
    return np.concatenate(points).reshape(-1)


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
  return mujoco.mj_name2id(model, kind, name)


def sensor_frame(index: RobotIndex, data: mujoco.MjData) -> dict[str, np.ndarray]:
  """The sensor terms of one frame, as training computes them."""
  return {
    "base_ang_vel": data.sensordata[index.gyro_adr : index.gyro_adr + 3].copy(),
    "projected_gravity": index.base_rot(data).T @ np.array([0.0, 0.0, -1.0]),
    "joint_pos": data.qpos[index.qpos_adr] - index.q0,
    "joint_vel": data.qvel[index.dof_adr].copy(),
  }


@dataclass
class SensorNoise:
  """Additive noise on the sensor terms: training's uniform half-widths (`widths`, the policy's
  `sensor_noise`) times `scale`; Gaussian noise takes them as its standard deviation."""

  kind: NoiseKind = "off"
  scale: float = 1.0
  widths: Mapping[str, float] | None = None
  """Half-width per sensor term; None: the policy's (`Observation` fills them in)."""

  def __post_init__(self) -> None:
    if self.kind not in ("off", "uniform", "gaussian"):
      raise ValueError(f"noise: expected off, uniform or gaussian, got '{self.kind}'")
    if self.scale < 0:
      raise ValueError(f"noise scale must be >= 0, got {self.scale}")

  def apply(self, frame: dict[str, np.ndarray], rng: np.random.Generator) -> None:
    if self.kind == "off" or self.scale == 0:
      return
    for name, width in (self.widths or V1_SENSOR_NOISE).items():
      x = frame[name]
      w = width * self.scale
      if self.kind == "uniform":
        frame[name] = x + rng.uniform(-w, w, size=x.shape)
      else:
        frame[name] = x + rng.normal(0.0, w, size=x.shape)


class Observation:
  """The policy input of a `policy.json`, step by step, with its history, noise and latency."""

  def __init__(
    self,
    policy: PolicyFile,
    model: mujoco.MjModel,
    *,
    latency_steps: int = 0,
    noise: SensorNoise | None = None,
    seed: int = 0,
    source: str = "",
  ) -> None:
    self.terms = term_layouts(policy)
    self.size = policy.observation.size
    self.index = RobotIndex(model, policy, source)
    self.num_actions = len(self.index.q0)
    noise = noise or SensorNoise()
    self.noise = SensorNoise(noise.kind, noise.scale, noise.widths or policy.sensor_noise)
    self.rng = np.random.default_rng(seed)
    self.delay = Fifo(latency_steps)
    self._history: dict[str, deque] = {t.name: deque(maxlen=t.history) for t in self.terms}
    n = self.num_actions
    sizes = {
      "last_action": n,
      "joint_pos": n,
      "joint_vel": n,
      "hand_keypoints": HAND_KEYPOINTS_SIZE,
    }
    for t in self.terms:
      expected = sizes.get(t.name)
      if expected is not None and t.frame_size != expected:
        raise ValueError(f"observation term '{t.name}': {t.frame_size} values, expected {expected}")

  def reset(self) -> None:
    self.delay.reset()
    for h in self._history.values():
      h.clear()

  def frame(
    self, data: mujoco.MjData, command: DeployCommand, last_action: np.ndarray
  ) -> dict[str, np.ndarray]:
    """This step's frame of every term, after noise and latency (before the history)."""
    sensed = sensor_frame(self.index, data)
    self.noise.apply(sensed, self.rng)
    frame = dict(self.delay.push(sensed))
    frame["last_action"] = np.asarray(last_action, dtype=np.float64).reshape(-1)
    frame["hand_keypoints"] = command.hand_keypoints
    frame["loco_command"] = command.loco
    frame["head_command"] = command.head
    return frame

  def __call__(
    self, data: mujoco.MjData, command: DeployCommand, last_action: np.ndarray
  ) -> np.ndarray:
    """(size,) float32: push this step's frame and return the policy input."""
    frame = self.frame(data, command, last_action)
    out = np.empty(self.size, dtype=np.float32)
    for t in self.terms:
      x = frame[t.name]
      if x.shape != (t.frame_size,):
        raise ValueError(
          f"observation term '{t.name}': got {x.shape[0]} values, policy.json says {t.frame_size}"
        )
      history = self._history[t.name]
      if not history:
        history.extend([x] * t.history)
      else:
        history.append(x)
      out[t.offset : t.offset + t.size] = np.concatenate(history)
    return out

  def split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
    """The input vector cut into its terms (for tests and logs)."""
    flat = np.asarray(obs).reshape(-1)
    return {t.name: flat[t.offset : t.offset + t.size] for t in self.terms}
