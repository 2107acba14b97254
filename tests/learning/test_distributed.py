"""Two gloo processes on the CPU: the AMP update keeps the ranks' discriminators identical, also
when one rank's replay buffer is still empty (the skip must not desynchronise the all-reduce)."""

from __future__ import annotations

import datetime
import os
import socket
from pathlib import Path
from typing import Any

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from cwi.learning.discriminator import AmpStyle
from cwi.learning.distributed import (
  Ranks,
  all_ranks_agree,
  broadcast_module,
  process_device,
  ranks_from_env,
)

DIM = 6


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, out: str) -> None:
  os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
  # A short timeout: a desynchronised collective fails the test instead of hanging it.
  dist.init_process_group(
    "gloo", rank=rank, world_size=world, timeout=datetime.timedelta(seconds=20)
  )
  torch.manual_seed(100 + rank)  # Each rank its own seed, as in training.
  gen = torch.Generator().manual_seed(rank)
  expert = {k: (lambda n, g=gen: torch.randn(n, DIM, generator=g)) for k in ("walk", "squat")}
  amp = AmpStyle("dual", DIM, expert, hidden_dims=(8,), lr=1e-2, generator=gen)
  for disc in amp.discriminators.values():
    broadcast_module(disc)
  windows = torch.randn(8, DIM, generator=gen) + rank
  # Rank 0 only ever sees walking envs: its squat buffer stays empty.
  squat = torch.zeros(8, dtype=torch.bool) if rank == 0 else torch.arange(8) % 2 == 0
  amp.record(windows, squat)
  amp.update(num_steps=2, batch_size=4)
  torch.save({k: d.state_dict() for k, d in amp.discriminators.items()}, f"{out}/rank{rank}.pt")
  dist.destroy_process_group()


def test_amp_update_keeps_ranks_identical_with_an_empty_buffer(tmp_path: Path) -> None:
  mp.spawn(_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
  states = [torch.load(tmp_path / f"rank{r}.pt") for r in range(2)]
  for name in ("walk", "squat"):
    for key, value in states[0][name].items():
      assert torch.equal(value, states[1][name][key]), f"{name}.{key} differs across ranks"
  # The walk D did train (both ranks had walk windows): not a trivially equal pair.
  fresh = _fresh_walk_state()
  assert any(not torch.equal(v, fresh[k]) for k, v in states[0]["walk"].items())


def _fresh_walk_state() -> dict[str, torch.Tensor]:
  torch.manual_seed(100)
  gen = torch.Generator().manual_seed(0)
  expert = {k: (lambda n, g=gen: torch.randn(n, DIM, generator=g)) for k in ("walk", "squat")}
  return AmpStyle("dual", DIM, expert, hidden_dims=(8,)).discriminators["walk"].state_dict()


def test_single_process_helpers_are_no_ops() -> None:
  assert all_ranks_agree(False) is False and all_ranks_agree(True) is True
  assert ranks_from_env().world_size >= 1


def test_bad_rank_env_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
  monkeypatch.setenv("WORLD_SIZE", "2")
  monkeypatch.setenv("RANK", "2")
  with pytest.raises(ValueError, match="RANK 2"):
    ranks_from_env()


def test_each_torchrun_process_takes_the_gpu_of_its_local_rank() -> None:
  second_of_two = Ranks(world_size=2, global_rank=1, local_rank=1)
  assert process_device("cuda", second_of_two) == "cuda:1"
  assert process_device("cuda:1", second_of_two) == "cuda:1"
  # The CPU is shared by the processes; one process keeps the device it was given.
  assert process_device("cpu", second_of_two) == "cpu"
  assert process_device("cuda", Ranks(1, 0, 0)) == "cuda"
  assert process_device("cuda:3", Ranks(1, 0, 0)) == "cuda:3"
  with pytest.raises(ValueError, match=r"--device cuda:0: .*cuda:1 for this one"):
    process_device("cuda:0", second_of_two)


def test_train_rejects_another_rank_s_gpu_before_building_anything(
  tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
  from cwi.scripts.train import run_training
  from tests.helpers import small_run

  monkeypatch.setenv("WORLD_SIZE", "2")
  monkeypatch.setenv("RANK", "0")
  monkeypatch.setenv("LOCAL_RANK", "0")
  options = small_run(tmp_path / "logs", tmp_path / "no_dataset", device="cuda:1")
  with pytest.raises(ValueError, match="LOCAL_RANK"):
    run_training(options, log=lambda _: None)
  assert not (tmp_path / "logs").exists()


def _train_worker(rank: int, world: int, port: int, out: str, dataset: str) -> None:
  from cwi.learning.runner import CwiRunner
  from cwi.scripts.train import run_training
  from tests.helpers import small_run

  os.environ.update(
    MASTER_ADDR="127.0.0.1",
    MASTER_PORT=str(port),
    WORLD_SIZE=str(world),
    RANK=str(rank),
    LOCAL_RANK=str(rank),
  )
  learn = CwiRunner.learn

  def learn_and_dump(self: CwiRunner, *args: Any, **kwargs: Any) -> None:
    learn(self, *args, **kwargs)
    alg = self.alg
    # Parameters only: rsl_rl keeps each rank's own observation normalisers (not synced there).
    state = {
      name: {k: p.detach().clone() for k, p in m.named_parameters()}
      for name, m in (("actor", alg.actor), ("critic", alg.critic))
    }
    if alg.amp is not None:
      state["amp"] = {k: d.state_dict() for k, d in alg.amp.discriminators.items()}
    torch.save(state, f"{out}/rank{rank}.pt")

  CwiRunner.learn = learn_and_dump  # type: ignore[method-assign]
  run_training(small_run(Path(out) / "logs", dataset, max_iterations=2), log=lambda _: None)


def test_two_process_cpu_training_keeps_parameters_identical(tmp_path: Path, oli_dataset) -> None:
  mp.spawn(
    _train_worker, args=(2, _free_port(), str(tmp_path), str(oli_dataset)), nprocs=2, join=True
  )
  ranks = [torch.load(tmp_path / f"rank{r}.pt") for r in range(2)]
  assert "amp" in ranks[0], "the teacher trains discriminators"
  flat = [_flatten(r) for r in ranks]
  assert flat[0].keys() == flat[1].keys()
  for key, value in flat[0].items():
    assert torch.equal(value, flat[1][key]), f"{key} differs across ranks"
  # Only rank 0 writes a run folder (one, with its summary).
  runs = list((tmp_path / "logs").glob("*/*"))
  assert len(runs) == 1 and (runs[0] / "summary.json").is_file(), runs


def _flatten(state: dict[str, Any], prefix: str = "") -> dict[str, torch.Tensor]:
  out: dict[str, torch.Tensor] = {}
  for k, v in state.items():
    if isinstance(v, dict):
      out.update(_flatten(v, f"{prefix}{k}."))
    else:
      out[f"{prefix}{k}"] = v
  return out
