"""Multi-process training helpers: gloo on the CPU (rsl_rl only knows NCCL on `cuda:<local_rank>`),
and the collectives the AMP discriminators need so every rank makes the same calls in the same
order. Every helper is a no-op in a single process."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class Ranks:
  world_size: int
  global_rank: int
  local_rank: int


def ranks_from_env() -> Ranks:
  """WORLD_SIZE / RANK / LOCAL_RANK as torchrun sets them (1 / 0 / 0 without torchrun)."""
  try:
    ranks = Ranks(
      int(os.getenv("WORLD_SIZE", "1")),
      int(os.getenv("RANK", "0")),
      int(os.getenv("LOCAL_RANK", "0")),
    )
  except ValueError as err:
    raise ValueError(f"WORLD_SIZE / RANK / LOCAL_RANK: expected integers ({err})") from None
  if ranks.world_size < 1 or not 0 <= ranks.global_rank < ranks.world_size:
    raise ValueError(
      f"RANK {ranks.global_rank}: expected 0 <= RANK < WORLD_SIZE {ranks.world_size}"
    )
  if not 0 <= ranks.local_rank < ranks.world_size:
    raise ValueError(f"LOCAL_RANK {ranks.local_rank}: expected 0 <= LOCAL_RANK < WORLD_SIZE")
  return ranks


def process_device(device: str, ranks: Ranks) -> str:
  """The device this process trains on. Under torchrun each process of a GPU run takes its own
  GPU, so `cuda` means cuda:<LOCAL_RANK> (the one device rsl_rl's multi-GPU path accepts, and
  torchrun passes LOCAL_RANK in the environment only); the CPU is shared by all processes, and one
  process keeps the device it was given."""
  if ranks.world_size == 1 or not device.startswith("cuda"):
    return device
  own = f"cuda:{ranks.local_rank}"
  if device in ("cuda", own):
    return own
  raise ValueError(
    f"--device {device}: under torchrun each process trains on the GPU of its LOCAL_RANK "
    f"({own} for this one); pass --device cuda"
  )


def init_cpu_process_group(ranks: Ranks) -> None:
  """Join the gloo process group (MASTER_ADDR / MASTER_PORT from the env, as torchrun sets them)."""
  if not dist.is_initialized():
    dist.init_process_group("gloo", rank=ranks.global_rank, world_size=ranks.world_size)


def is_distributed() -> bool:
  return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def all_ranks_agree(flag: bool, device: str | torch.device = "cpu") -> bool:
  """True only if `flag` holds on every rank: a step that some rank must skip is skipped by all,
  so the collectives inside it stay matched."""
  if not is_distributed():
    return flag
  t = torch.tensor([1 if flag else 0], dtype=torch.int32, device=device)
  dist.all_reduce(t, op=dist.ReduceOp.MIN)
  return bool(t.item())


def all_gather_rows(x: torch.Tensor) -> torch.Tensor:
  """The rows of every rank's `x` (same shape on all ranks), rank 0's first."""
  if not is_distributed():
    return x
  parts = [torch.empty_like(x) for _ in range(dist.get_world_size())]
  dist.all_gather(parts, x.contiguous())
  return torch.cat(parts)


def broadcast_module(module: nn.Module) -> None:
  """Make every rank's parameters and buffers (normalisers) rank 0's."""
  if not is_distributed():
    return
  for t in module.state_dict().values():
    dist.broadcast(t, src=0)


def configure_cpu_processes(runner: Any) -> None:
  """rsl_rl's `OnPolicyRunner._configure_multi_gpu` for a CPU device: the same runner fields, but
  gloo and no CUDA device check."""
  ranks = ranks_from_env()
  runner.gpu_world_size = ranks.world_size
  runner.is_distributed = ranks.world_size > 1
  runner.gpu_local_rank = ranks.local_rank if runner.is_distributed else 0
  runner.gpu_global_rank = ranks.global_rank if runner.is_distributed else 0
  if not runner.is_distributed:
    runner.cfg["multi_gpu"] = None
    return
  runner.cfg["multi_gpu"] = {
    "global_rank": ranks.global_rank,
    "local_rank": ranks.local_rank,
    "world_size": ranks.world_size,
  }
  init_cpu_process_group(ranks)
