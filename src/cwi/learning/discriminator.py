"""Dual AMP discriminators (paper Sec. III-C, Eqs. 4-5): LSGAN-GP discriminators over lower-body
windows, their policy replay buffers and the routed style reward.

Windows are the `amp` observation group: (N, W*D) frame-major, W = 4 frames of D = 82 features, or
(N, W, D); expert windows come from `cwi.env.data.ExpertWindows(...).sample(n)`. `AmpStyle` is what
the algorithm holds: D_walk scores (and learns from) envs with a nonzero velocity goal, D_squat
those with a zero one (`amp_cond`); the "single" ablation pools both libraries into one
discriminator and "none" gives a style reward of 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from itertools import pairwise
from pathlib import Path
from typing import Any, get_args

import torch
from rsl_rl.modules.normalization import EmpiricalNormalization
from torch import nn

from cwi.env.data import ExpertWindows
from cwi.env.rewards import amp_style_reward
from cwi.learning.distributed import all_gather_rows, all_ranks_agree
from cwi.learning.options import AmpMode

Sampler = Callable[[int], torch.Tensor]
"""An expert sampler: n -> (n, W, D) or (n, W*D) windows."""

AMP_MODES: tuple[AmpMode, ...] = get_args(AmpMode)
LIBRARIES = ("walk", "squat")
"""The M_l libraries, which are also the dual mode's discriminator names."""
POOLED = "pooled"
"""The single mode's discriminator name."""


class Discriminator(nn.Module):
  """D(tau): input normaliser, then an MLP (ReLU hidden layers, linear scalar output) -> (B,).

  The normaliser (rsl_rl's `EmpiricalNormalization`, running mean/std over all inputs) has no
  parameters and changes only through `update_normalizer`, never through a loss or a forward pass.
  Like rsl_rl's, it only updates while the module is in training mode."""

  def __init__(
    self, input_dim: int, hidden_dims: Sequence[int] = (1024, 512), normalizer_eps: float = 1e-2
  ) -> None:
    super().__init__()
    if input_dim < 1:
      raise ValueError(f"input_dim must be positive, got {input_dim}")
    self.input_dim = input_dim
    self.normalizer = EmpiricalNormalization(input_dim, eps=normalizer_eps)
    layers: list[nn.Module] = []
    width = input_dim
    for hidden in hidden_dims:
      layers += [nn.Linear(width, hidden), nn.ReLU()]
      width = hidden
    self.trunk = nn.Sequential(*layers)
    self.head = nn.Linear(width, 1)

  def flatten(self, windows: torch.Tensor) -> torch.Tensor:
    """(B, input_dim) from (B, W, D) or (B, W*D) windows (frame-major, as the `amp` group)."""
    # An explicit width, not -1: an empty batch (no env of this kind) must reshape too.
    flat = (
      windows.reshape(windows.shape[0], math.prod(windows.shape[1:]))
      if windows.ndim == 3
      else windows
    )
    if flat.ndim != 2 or flat.shape[1] != self.input_dim:
      shape = tuple(windows.shape)
      raise ValueError(f"windows {shape}: expected (B, {self.input_dim}) or (B, W, D)")
    return flat

  def normalize(self, windows: torch.Tensor) -> torch.Tensor:
    """(B, input_dim) the normalised input the MLP sees (the normaliser is not updated)."""
    return self.normalizer(self.flatten(windows))

  def score(self, normalized: torch.Tensor) -> torch.Tensor:
    """(B,) the MLP's output on already normalised inputs."""
    return self.head(self.trunk(normalized)).squeeze(-1)

  def forward(self, windows: torch.Tensor) -> torch.Tensor:
    """(B,) D(tau) of raw windows (B, W, D) or (B, W*D)."""
    return self.score(self.normalize(windows))

  @torch.no_grad()
  def update_normalizer(self, windows: torch.Tensor) -> None:
    """Fold a batch of raw windows (expert or policy) into the running mean/std."""
    self.normalizer.update(self.flatten(windows))


def lsgan_gp_loss(
  disc: Discriminator, expert: torch.Tensor, policy: torch.Tensor, w_gp: float = 10.0
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
  """The paper's Eq. 4: E_M[(D - 1)^2] + E_pi[(D + 1)^2] + w_gp / 2 * E_M[||grad_tau D(tau)||^2].

  The gradient is taken w.r.t. the *normalised* window the MLP sees, as in Peng et al.'s AMP code
  (IsaacGymEnvs/ASE set requires_grad after `_preproc_amp_obs`): the penalty is then in the same
  units for all 328 inputs (m, rad, rad/s, 6-D rotations) and does not drift with the running
  statistics. (W.r.t. the raw window it would be this gradient divided by std + eps per feature.)

  w_gp / 2 is the paper's constant; w_gp = 10 is AMP's (Peng et al. 2021) value, i.e. a factor 5 on
  the mean squared gradient norm, which is IsaacGymEnvs' `disc_grad_penalty: 5`. The normaliser is
  held fixed here; update it after the optimiser step.

  Returns (loss, stats) with detached scalars: `d_expert`, `d_policy` (mean D), `expert_loss`,
  `policy_loss`, `grad_penalty` (E||grad||^2, before the factor) and `loss`."""
  expert_in = disc.normalize(expert).detach().requires_grad_(True)
  policy_in = disc.normalize(policy).detach()
  d_expert = disc.score(expert_in)
  d_policy = disc.score(policy_in)
  expert_loss = (d_expert - 1.0).square().mean()
  policy_loss = (d_policy + 1.0).square().mean()
  # create_graph: the penalty itself is differentiated w.r.t. the parameters.
  (grad,) = torch.autograd.grad(d_expert.sum(), expert_in, create_graph=True)
  grad_penalty = grad.square().sum(dim=-1).mean()
  loss = expert_loss + policy_loss + 0.5 * w_gp * grad_penalty
  stats = {
    "d_expert": d_expert.detach().mean(),
    "d_policy": d_policy.detach().mean(),
    "expert_loss": expert_loss.detach(),
    "policy_loss": policy_loss.detach(),
    "grad_penalty": grad_penalty.detach(),
    "loss": loss.detach(),
  }
  return loss, stats


def style_reward(d: torch.Tensor) -> torch.Tensor:
  """(B,) the paper's Eq. 5, max(0, 1 - 0.25 (d - 1)^2) (`cwi.env.rewards.amp_style_reward`)."""
  return amp_style_reward(d)


class ReplayBuffer:
  """FIFO ring of the last `capacity` policy windows, stored flat (capacity, dim) on `device`."""

  def __init__(
    self,
    capacity: int,
    dim: int,
    device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.float32,
  ) -> None:
    if capacity < 1 or dim < 1:
      raise ValueError(f"capacity and dim must be positive, got {capacity}, {dim}")
    self.capacity = capacity
    self.dim = dim
    self.data = torch.zeros(capacity, dim, device=device, dtype=dtype)
    self._next: int = 0
    self._size: int = 0

  def __len__(self) -> int:
    return self._size

  def insert(self, x: torch.Tensor) -> None:
    """Append windows (n, dim) or (n, W, D), overwriting the oldest once full."""
    if x.ndim < 2 or math.prod(x.shape[1:]) != self.dim:
      raise ValueError(f"windows {tuple(x.shape)}: expected (n, {self.dim})")
    flat = x.detach().reshape(x.shape[0], self.dim)
    n = min(flat.shape[0], self.capacity)
    if n == 0:
      return
    index = (self._next + torch.arange(n, device=self.data.device)) % self.capacity
    self.data[index] = flat[-n:].to(self.data)
    self._next = (self._next + n) % self.capacity
    self._size = min(self._size + n, self.capacity)

  def sample(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """(n, dim) windows drawn uniformly with replacement from those stored."""
    if self._size == 0:
      raise RuntimeError("sampling an empty replay buffer")
    # Before the first wrap the stored rows are 0.._size-1; after it, all rows.
    index = torch.randint(0, self._size, (n,), device=self.data.device, generator=generator)
    return self.data[index]

  def latest(self, n: int) -> torch.Tensor:
    """(min(n, len), dim) the most recently inserted windows, oldest first."""
    k = min(n, self._size)
    index = (self._next - k + torch.arange(k, device=self.data.device)) % self.capacity
    return self.data[index]

  def state_dict(self) -> dict[str, Any]:
    """The stored rows as they lie in the ring (only the filled ones) and the write cursor. A full
    ring's rows are the buffer's own tensor, not a copy (0.25 GB at 200 k windows): save it
    before inserting more."""
    full = self._size == self.capacity
    return {
      "capacity": self.capacity,
      "dim": self.dim,
      "next": self._next,
      "size": self._size,
      # A slice would save its whole storage: copy the filled rows of a ring not yet full.
      "data": self.data if full else self.data[: self._size].clone(),
    }

  def load_state_dict(self, state: Mapping[str, Any], source: str = "state") -> None:
    """Restore `state_dict()`: exactly (rows, cursor, hence sampling) at the same capacity; at
    another capacity the newest windows that fit, oldest first. `source` names the file in the
    errors."""
    capacity, size, cursor, data = (state.get(k) for k in ("capacity", "size", "next", "data"))
    if not (isinstance(capacity, int) and capacity >= 1):
      raise ValueError(f"{source}: field 'capacity': expected a positive integer, got {capacity!r}")
    if not (isinstance(size, int) and 0 <= size <= capacity):
      raise ValueError(f"{source}: field 'size': expected 0..{capacity}, got {size!r}")
    if not isinstance(cursor, int) or not 0 <= cursor < capacity:
      raise ValueError(f"{source}: field 'next': expected 0..{capacity - 1}, got {cursor!r}")
    if size < capacity and cursor != size:
      raise ValueError(f"{source}: field 'next': {cursor} does not fit size {size} of {capacity}")
    if not (isinstance(data, torch.Tensor) and tuple(data.shape) == (size, self.dim)):
      shape = tuple(data.shape) if isinstance(data, torch.Tensor) else type(data).__name__
      raise ValueError(
        f"{source}: field 'data': expected ({size}, {self.dim}) windows of {self.dim} values per "
        f"window, got {shape}"
      )
    data = data.to(self.data)
    if capacity == self.capacity:
      self.data[:size] = data
      self._next, self._size = cursor, size
      return
    # Oldest first: after the wrap the oldest row is the one the cursor points at.
    ordered = torch.cat([data[cursor:], data[:cursor]]) if size == capacity else data
    self._next = self._size = 0
    self.insert(ordered)


def pooled_sampler(samplers: Sequence[Sampler], weights: Sequence[float]) -> Sampler:
  """A sampler over several expert sources, each giving a share of n proportional to its weight.

  The split is stratified (deterministic counts from the cumulative weights), not random."""
  if len(samplers) != len(weights) or not samplers:
    raise ValueError("pooled_sampler needs one positive weight per sampler")
  if any(not (w > 0 and math.isfinite(w)) for w in weights):
    raise ValueError(f"pool weights must be positive and finite, got {list(weights)}")
  total = sum(weights)
  cumulative = [sum(weights[: i + 1]) / total for i in range(len(weights))]

  def sample(n: int) -> torch.Tensor:
    bounds = [0, *(round(n * c) for c in cumulative)]
    counts = [hi - lo for lo, hi in pairwise(bounds)]
    parts = [s(k) for s, k in zip(samplers, counts, strict=True) if k > 0]
    return torch.cat([p.reshape(p.shape[0], -1) for p in parts])

  return sample


class AmpStyle:
  """The style side of CWI for the algorithm: discriminators, replay buffers, expert samplers and
  their own Adam optimisers (fixed lr; never the policy's adaptive learning rate).

  Modes: "dual" (D_walk for envs with a nonzero velocity goal, D_squat for zero_velocity envs),
  "single" (one D on both libraries pooled in proportion to their number of windows, i.e. uniform
  over the pooled set of windows; give the counts as `pool_weights`, which `from_libraries` does),
  "none" (style reward 0, nothing recorded or trained).

  The rewards are the unweighted Eq. 5 values in [0, 1]; the style group weight (2.0) and the
  reward dt scaling are the caller's."""

  def __init__(
    self,
    mode: AmpMode,
    input_dim: int,
    expert: Mapping[str, Sampler] | None = None,
    *,
    pool_weights: Mapping[str, float] | None = None,
    hidden_dims: Sequence[int] = (1024, 512),
    buffer_capacity: int = 100_000,
    lr: float = 1e-4,
    betas: tuple[float, float] = (0.9, 0.999),
    head_weight_decay: float = 0.0,
    w_gp: float = 10.0,
    device: str | torch.device = "cpu",
    generator: torch.Generator | None = None,
  ) -> None:
    if mode not in AMP_MODES:
      raise ValueError(f"mode must be one of {AMP_MODES}, got {mode!r}")
    self.mode = mode
    self.input_dim = input_dim
    self.w_gp = w_gp
    self.device = torch.device(device)
    self.generator = generator
    self.samplers: dict[str, Sampler] = {}
    if mode != "none":
      missing = [k for k in LIBRARIES if expert is None or k not in expert]
      if missing:
        raise ValueError(f"mode {mode!r} needs expert samplers for {missing}")
      assert expert is not None
      if mode == "dual":
        self.samplers = {k: expert[k] for k in LIBRARIES}
      else:
        if pool_weights is None or any(k not in pool_weights for k in LIBRARIES):
          raise ValueError("mode 'single' needs pool_weights (window counts) for walk and squat")
        self.samplers = {
          POOLED: pooled_sampler(
            [expert[k] for k in LIBRARIES], [float(pool_weights[k]) for k in LIBRARIES]
          )
        }
    self.frozen = False
    """Set by `freeze`: the discriminators score (and windows are recorded, for the log) but are
    never trained, their normalisers included (a student on its teacher's style reward)."""
    self.discriminators: dict[str, Discriminator] = {}
    self.buffers: dict[str, ReplayBuffer] = {}
    self.optimizers: dict[str, torch.optim.Adam] = {}
    for name in self.samplers:
      disc = Discriminator(input_dim, hidden_dims).to(self.device)
      self.discriminators[name] = disc
      self.buffers[name] = ReplayBuffer(buffer_capacity, input_dim, self.device)
      self.optimizers[name] = torch.optim.Adam(
        [
          {"params": disc.trunk.parameters(), "weight_decay": 0.0},
          {"params": disc.head.parameters(), "weight_decay": head_weight_decay},
        ],
        lr=lr,
        betas=betas,
      )

  @classmethod
  def from_libraries(
    cls,
    mode: AmpMode,
    libraries: Mapping[str, str | Path],
    device: str | torch.device = "cpu",
    **kwargs: Any,
  ) -> AmpStyle:
    """From the walk and squat M_l libraries (`cwi.env.data.library_paths`); pool weights are their
    window counts."""
    windows = {k: ExpertWindows(libraries[k], device=device) for k in LIBRARIES}
    dims = {w.window * w.feature_dim for w in windows.values()}
    if len(dims) != 1:
      raise ValueError(f"walk and squat windows differ in size: {sorted(dims)}")
    return cls(
      mode,
      dims.pop(),
      {k: w.sample for k, w in windows.items()},
      pool_weights={k: float(len(w.starts)) for k, w in windows.items()},
      device=device,
      **kwargs,
    )

  @property
  def names(self) -> tuple[str, ...]:
    """The discriminators' names: ("walk", "squat"), ("pooled",) or ()."""
    return tuple(self.discriminators)

  def reward(self, windows: torch.Tensor, zero_velocity: torch.Tensor) -> torch.Tensor:
    """(N,) style reward of each env's window from its active discriminator; no gradients.

    windows (N, W*D) or (N, W, D); zero_velocity (N,) or (N, 1), bool or 0/1 (`amp_cond`)."""
    n = windows.shape[0]
    if self.mode == "none":
      return torch.zeros(n, device=self.device)
    windows = windows.to(self.device)
    with torch.no_grad():
      if self.mode == "single":
        return style_reward(self.discriminators[POOLED](windows))
      squat = self._zero_velocity(zero_velocity, n)
      # Both Ds run on the whole batch and `where` keeps the active one's score per env: the same
      # result as indexing, without a host sync or data-dependent shapes.
      d = torch.where(
        squat, self.discriminators["squat"](windows), self.discriminators["walk"](windows)
      )
      return style_reward(d)

  def record(self, windows: torch.Tensor, zero_velocity: torch.Tensor) -> None:
    """Put each policy window into the replay buffer of its active discriminator only."""
    if self.mode == "none":
      return
    n = windows.shape[0]
    flat = windows.detach().reshape(n, self.input_dim).to(self.device)
    if self.mode == "single":
      self.buffers[POOLED].insert(flat)
      return
    squat = self._zero_velocity(zero_velocity, n)
    self.buffers["squat"].insert(flat[squat])
    self.buffers["walk"].insert(flat[~squat])

  def update(self, num_steps: int, batch_size: int) -> dict[str, float]:
    """Train each discriminator `num_steps` times on `batch_size` of its own expert windows vs its
    own replay buffer; one with an empty buffer is skipped. Returns means over the steps per
    discriminator (`{name}/d_expert`, `/d_policy`, `/grad_penalty`, `/loss`, `/expert_loss`,
    `/policy_loss`) and `{name}/style_reward`, the mean reward of its latest `batch_size` policy
    windows under the updated discriminator."""
    if num_steps < 1 or batch_size < 1:
      raise ValueError(f"num_steps and batch_size must be positive, got {num_steps}, {batch_size}")
    log: dict[str, float] = {}
    for name, disc in self.discriminators.items():
      buffer = self.buffers[name]
      # Skipped on every rank if empty on one: the steps below all-reduce, and a rank that skips
      # alone would pair its next collective with another rank's gradient all-reduce.
      if not all_ranks_agree(len(buffer) > 0, self.device):
        continue
      if self.frozen:
        with torch.no_grad():
          log[f"{name}/style_reward"] = style_reward(disc(buffer.latest(batch_size))).mean().item()
        continue
      optimizer = self.optimizers[name]
      disc.train()
      sums: dict[str, torch.Tensor] = {}
      for _ in range(num_steps):
        expert = disc.flatten(self.samplers[name](batch_size).to(self.device))
        policy = buffer.sample(batch_size, self.generator)
        loss, stats = lsgan_gp_loss(disc, expert, policy, self.w_gp)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        _all_reduce_gradients(disc)
        optimizer.step()
        # After the step, so each loss saw one fixed normalisation; one call on both batches equals
        # two (the running moments merge exactly).
        # Every rank's batches: the normalisers stay identical across ranks.
        disc.update_normalizer(all_gather_rows(torch.cat([expert, policy])))
        for key, value in stats.items():
          sums[key] = sums[key] + value if key in sums else value
      with torch.no_grad():
        recent = style_reward(disc(buffer.latest(batch_size))).mean()
      # One host sync per discriminator and update, not per step.
      log.update({f"{name}/{k}": (v / num_steps).item() for k, v in sums.items()})
      log[f"{name}/style_reward"] = recent.item()
    return log

  def state_dict(self) -> dict[str, Any]:
    """Mode, discriminators (normalisers included) and optimisers; not the replay buffers."""
    return {
      "mode": self.mode,
      "discriminators": {k: d.state_dict() for k, d in self.discriminators.items()},
      "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
    }

  def load_state_dict(self, state: Mapping[str, Any]) -> None:
    """Restore what `state_dict` saved; the mode must match."""
    if state["mode"] != self.mode:
      raise ValueError(f"state is for mode {state['mode']!r}, this AmpStyle is {self.mode!r}")
    for name, disc in self.discriminators.items():
      disc.load_state_dict(state["discriminators"][name])
      self.optimizers[name].load_state_dict(state["optimizers"][name])

  def replay_state_dict(self) -> dict[str, Any]:
    """The policy windows in the replay buffers (kept out of `state_dict`: 2 x 200 k windows are
    about 0.5 GB, so `CwiRunner` writes them beside the checkpoint, once per run folder)."""
    return {"mode": self.mode, "buffers": {k: b.state_dict() for k, b in self.buffers.items()}}

  def load_replay_state_dict(self, state: Mapping[str, Any], source: str = "state") -> None:
    """Refill the replay buffers from `replay_state_dict()`; the mode and names must match."""
    if state.get("mode") != self.mode:
      mode = state.get("mode")
      raise ValueError(f"{source}: replay buffers of AMP mode {mode!r}, not {self.mode!r}")
    buffers = state.get("buffers")
    if not isinstance(buffers, Mapping) or set(buffers) != set(self.buffers):
      found = sorted(buffers) if isinstance(buffers, Mapping) else type(buffers).__name__
      raise ValueError(f"{source}: field 'buffers': expected {sorted(self.buffers)}, got {found}")
    for name, buffer in self.buffers.items():
      buffer.load_state_dict(buffers[name], source=f"{source}: buffer '{name}'")

  def load_discriminators(self, state: Mapping[str, Any], source: str = "state") -> None:
    """Start from the discriminators (weights and input normalisers) of another run's
    `state_dict()`, e.g. the teacher's; the optimisers stay this run's own. `source` names where
    the state comes from in the errors."""
    if state["mode"] != self.mode:
      raise ValueError(f"{source}: discriminators of AMP mode {state['mode']!r}, not {self.mode!r}")
    for name, disc in self.discriminators.items():
      saved = state["discriminators"].get(name)
      if saved is None:
        names = list(state["discriminators"])
        raise ValueError(f"{source}: no discriminator '{name}' (it has {names})")
      try:
        disc.load_state_dict(saved)
      except RuntimeError as err:
        raise ValueError(
          f"{source}: discriminator '{name}' does not fit this one ({self.input_dim} inputs; "
          f"algorithm.amp.hidden_dims must be the saved run's): {err}"
        ) from err

  def freeze(self) -> None:
    """Stop training the discriminators (see `frozen`); their scores no longer change."""
    self.frozen = True
    for disc in self.discriminators.values():
      disc.eval()
      disc.requires_grad_(False)

  def _zero_velocity(self, zero_velocity: torch.Tensor, n: int) -> torch.Tensor:
    flags = zero_velocity.reshape(-1).to(self.device)
    if flags.shape[0] != n:
      raise ValueError(f"zero_velocity {tuple(zero_velocity.shape)}: expected ({n},) or ({n}, 1)")
    return flags if flags.dtype == torch.bool else flags != 0


def _all_reduce_gradients(module: nn.Module) -> None:
  """Average the gradients over the processes of a multi-GPU run (as rsl_rl does for the policy);
  a no-op in a single process."""
  if not (torch.distributed.is_available() and torch.distributed.is_initialized()):
    return
  world = torch.distributed.get_world_size()
  for p in module.parameters():
    if p.grad is not None:
      torch.distributed.all_reduce(p.grad, op=torch.distributed.ReduceOp.SUM)
      p.grad /= world
