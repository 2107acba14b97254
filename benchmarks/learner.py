"""Samples per second of CWI's learner update alone (no env): MultiCriticPPO + AMP + BC.

  python benchmarks/learner.py --num-envs 256 --torch-threads 1      # CPU
  python benchmarks/learner.py --device cuda:0 --out learner.json    # GPU, 4096 envs x 24 steps
  python benchmarks/learner.py --iteration-share                     # + the learner's share of
                                                                     #   a real training iteration

Each configuration builds a `MultiCriticPPO` directly, as `build_multi_critic_ppo` would from
`cwi_runner_cfg` (the same PPO constants, 5 epochs x 4 mini-batches, and the AMP cfg's update steps
and batch size), with the Oli teacher's observation sizes, `rsl_rl.models.MLPModel` actor / critic
(512, 256, 128, obs normalisation) and random data: the `GroupedRolloutStorage` is filled through
`act` / `process_env_step` on random observations (num_envs x num_steps_per_env), the dual
`AmpStyle`'s replay buffers are pre-filled to capacity and its expert samplers return random
(n, 4, 82) windows. Configurations: `teacher` (PPO + D_walk + D_squat), `student` (the same plus BC
toward a frozen random teacher MLP, teacher actions in the storage), `ppo` (teacher sizes, AMP
"none", the reference), `rsl_rl` (stock `rsl_rl.algorithms.PPO` with one value head on the same
models and storage sizes: what mjlab's baseline task trains with) and `dual` (FALCON*'s
`DualAgentPPO`: two actor and two critic MLPs of the same sizes, AMP "none"; compare with `ppo`).
Timed: `compute_returns` + `update()` over `--repeats` updates after `--warmup` (cuda
synchronised); `amp.update` is wrapped to time the AMP part separately, so ppo = update - amp.
The storage is filled once: `update()` only rewinds its write cursor.

`--iteration-share` runs `run_training` (teacher, dual AMP) for a few iterations and reads rsl_rl's
collection / learning times per iteration (the values its logger prints as "Collection time" and
"Learning time", captured by wrapping `Logger.log` for the run), and the `AmpStyle.update` time
inside the learning time. Target: learning is at most `TARGET_SHARE` of an iteration at 4096 envs on
a GPU; on a CPU the env is far slower relative to the learner, so the CPU share differs.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import functools
import gc
import io
import json
import statistics
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import torch

warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*", category=FutureWarning)

NUM_ACTIONS = 31
OBS_DIMS = {"teacher": 295, "critic": 295, "amp": 328, "amp_cond": 1}
"""The Oli teacher task's observation groups (what its storage holds)."""
STUDENT_DIM = 1014
"""The Oli student's `student` group (the student task has it on top of OBS_DIMS)."""
AMP_WINDOW = (4, 82)
CONFIGS = ("teacher", "student", "ppo", "rsl_rl", "dual")
NUM_LOWER_ACTIONS = 12
"""Oli's leg joints: FALCON*'s lower agent's action slice (`dual`)."""
TARGET_SHARE = 0.2
"""Learning may take at most this share of an iteration (4096 envs, GPU)."""


def _sync(device: str) -> None:
  if device.startswith("cuda"):
    torch.cuda.synchronize()


def _obs(stage: str, n: int, device: str, gen: torch.Generator):
  from tensordict import TensorDict

  dims = dict(OBS_DIMS)
  if stage == "student":
    dims["student"] = STUDENT_DIM
  data = {k: torch.randn(n, d, device=device, generator=gen) for k, d in dims.items()}
  data["amp_cond"] = (torch.rand(n, 1, device=device, generator=gen) < 0.3).float()
  return TensorDict(data, batch_size=[n], device=device)


AMP_OVERRIDES: dict[str, int] = {}
"""`--amp-batch-size` / `--amp-update-steps`: set on every configuration's AMP cfg."""
PPO_OVERRIDES: dict[str, int] = {}
"""`--num-mini-batches` / `--num-learning-epochs`: set on every configuration's algorithm cfg."""


def _cfg(config: str) -> dict:
  """The registered Oli task's learner cfg (`cwi.tasks.rl_cfg.rl_cfg`) as the runner's dict."""
  from cwi.learning.build import without_unset_options
  from cwi.tasks.rl_cfg import rl_cfg

  cfg = asdict(rl_cfg("oli", "student" if config == "student" else "teacher"))
  cfg["obs_groups"] = {k: list(v) for k, v in cfg["obs_groups"].items()}
  for key in ("actor", "critic"):  # as MjlabOnPolicyRunner strips them before building
    cfg[key] = without_unset_options(cfg[key])
  if config in ("ppo", "rsl_rl", "dual"):
    cfg["algorithm"]["amp"]["mode"] = "none"
  return cfg


def _ppo_kwargs(cfg: dict) -> dict:
  """The plain PPO kwargs of the algorithm cfg, as `build_multi_critic_ppo` passes them."""
  from cwi.learning.config import CWI_FIELDS

  alg = dict(cfg["algorithm"])
  for key in ("class_name", "share_cnn_encoders", "rnd_cfg", "symmetry_cfg", *CWI_FIELDS):
    alg.pop(key, None)
  return alg


def _model(obs, obs_groups: dict, obs_set: str, model_cfg: dict, out: int, device: str):
  from rsl_rl.models import MLPModel

  from cwi.learning.dual_agent import SplitMLPModel

  kw = copy.deepcopy(model_cfg)
  kw.pop("class_name", None)
  cls = SplitMLPModel if "parts" in kw else MLPModel
  return cls(obs, obs_groups, obs_set, out, **kw).to(device)


def _amp(amp_cfg: dict, device: str, gen: torch.Generator):
  from cwi.learning.discriminator import LIBRARIES, AmpStyle

  if amp_cfg["mode"] == "none":
    return None

  def expert(n: int) -> torch.Tensor:
    return torch.randn(n, *AMP_WINDOW, device=device, generator=gen)

  dim = AMP_WINDOW[0] * AMP_WINDOW[1]
  amp = AmpStyle(
    amp_cfg["mode"],
    dim,
    dict.fromkeys(LIBRARIES, expert),
    hidden_dims=tuple(amp_cfg["hidden_dims"]),
    buffer_capacity=int(amp_cfg["replay_capacity"]),
    lr=float(amp_cfg["learning_rate"]),
    w_gp=float(amp_cfg["grad_penalty_weight"]),
    device=device,
  )
  chunk = 50_000
  for buffer in amp.buffers.values():  # steady state: full replay buffers
    for start in range(0, buffer.capacity, chunk):
      k = min(chunk, buffer.capacity - start)
      buffer.insert(torch.randn(k, dim, device=device, generator=gen))
  return amp


def build(config: str, num_envs: int, num_steps: int, device: str, seed: int = 0):
  """(alg, last_obs): the config's algorithm with its storage filled by one random rollout."""
  from dataclasses import replace

  from rsl_rl.algorithms import PPO
  from rsl_rl.storage import RolloutStorage

  from cwi.learning.bc import BcSchedule
  from cwi.learning.config import CwiLearnerCfg, active_reward_groups
  from cwi.learning.mc_ppo import MultiCriticPPO
  from cwi.learning.storage import GroupedRolloutStorage

  gen = torch.Generator(device=device).manual_seed(seed)
  torch.manual_seed(seed)
  cfg = _cfg(config)
  cfg["algorithm"]["amp"].update(AMP_OVERRIDES)
  cfg["algorithm"].update(PPO_OVERRIDES)
  stage = "student" if config == "student" else "teacher"
  obs = _obs(stage, num_envs, device, gen)
  stock = config == "rsl_rl"
  # The value heads of the groups with rewards (no style head without AMP), as the build derives.
  groups = active_reward_groups(cfg["algorithm"]["reward_groups"], cfg["algorithm"]["amp"]["mode"])
  heads = 1 if stock else len(groups)
  agents = None
  if config == "dual":
    from cwi.learning.dual_agent import agents_for

    agents = agents_for(NUM_LOWER_ACTIONS, NUM_ACTIONS, groups)
    cfg["actor"]["parts"] = [list(a.actions) for a in agents]
    cfg["critic"]["parts"] = [list(a.heads) for a in agents]
  actor = _model(obs, cfg["obs_groups"], "actor", cfg["actor"], NUM_ACTIONS, device)
  critic = _model(obs, cfg["obs_groups"], "critic", cfg["critic"], heads, device)
  if stock:
    storage = RolloutStorage("rl", num_envs, num_steps, obs, [NUM_ACTIONS], device)
    alg = PPO(actor, critic, storage, device=device, **_ppo_kwargs(cfg))
  else:
    distill = config == "student"
    teacher, bc = None, None
    if distill:
      teacher_groups = {**cfg["obs_groups"], "actor": cfg["obs_groups"]["teacher"]}
      teacher = _model(obs, teacher_groups, "actor", cfg["actor"], NUM_ACTIONS, device).eval()
      bc_cfg = cfg["algorithm"].get("bc")
      bc = BcSchedule(**bc_cfg) if bc_cfg else BcSchedule("linear", 1.0, 0.1, end_iter=1000)
    storage = GroupedRolloutStorage(
      num_envs, num_steps, obs, [NUM_ACTIONS], heads, with_teacher_actions=distill, device=device
    )
    learner = CwiLearnerCfg.from_dict(cfg["algorithm"])
    learner = replace(learner, reward_groups=groups, bc=bc)
    algorithm_class, extra = MultiCriticPPO, {}
    if agents is not None:
      from cwi.learning.dual_agent import DualAgentPPO

      algorithm_class, extra = DualAgentPPO, {"agents": agents}
    alg = algorithm_class(
      actor,
      critic,
      storage,
      learner=learner,
      amp=_amp(cfg["algorithm"]["amp"], device, gen),
      teacher=teacher,
      device=device,
      **_ppo_kwargs(cfg),
      **extra,
    )
  alg.train_mode()
  with torch.inference_mode():
    for _ in range(num_steps):
      alg.act(obs)
      obs = _obs(stage, num_envs, device, gen)
      dones = (torch.rand(num_envs, device=device, generator=gen) < 0.02).long()
      extras = {
        "reward_groups": 0.02 * torch.rand(num_envs, len(groups), device=device, generator=gen),
        "time_outs": torch.rand(num_envs, device=device, generator=gen) < 0.01,
      }
      rewards = 0.02 * torch.rand(num_envs, device=device, generator=gen)
      alg.process_env_step(obs, rewards, dones, extras)
  return alg, obs


class _Stopwatch:
  """Wraps a callable, summing its synchronised wall time."""

  def __init__(self, fn: Callable, device: str) -> None:
    self.fn, self.device, self.total, self.calls = fn, device, 0.0, 0

  def __call__(self, *args, **kwargs):
    _sync(self.device)
    start = time.perf_counter()
    out = self.fn(*args, **kwargs)
    _sync(self.device)
    self.total += time.perf_counter() - start
    self.calls += 1
    return out


def run_config(config: str, args: argparse.Namespace) -> dict:
  start = time.perf_counter()
  alg, last_obs = build(config, args.num_envs, args.num_steps, args.device)
  build_s = time.perf_counter() - start
  amp_watch = None
  if getattr(alg, "amp", None) is not None:
    amp_watch = _Stopwatch(alg.amp.update, args.device)
    alg.amp.update = amp_watch  # instance attribute: what MultiCriticPPO.update calls
  rows = []
  try:
    for i in range(args.warmup + args.repeats):
      amp_before = amp_watch.total if amp_watch else 0.0
      alg.storage.step = alg.storage.num_transitions_per_env  # a full rollout, as after collection
      _sync(args.device)
      t0 = time.perf_counter()
      with torch.inference_mode():
        alg.compute_returns(last_obs)
      _sync(args.device)
      t1 = time.perf_counter()
      alg.update()
      _sync(args.device)
      t2 = time.perf_counter()
      if i >= args.warmup:
        amp_s = (amp_watch.total - amp_before) if amp_watch else 0.0
        rows.append({"returns_s": t1 - t0, "update_s": t2 - t1, "amp_s": amp_s})
  finally:
    peak = torch.cuda.max_memory_allocated() if args.device.startswith("cuda") else None
    del alg, last_obs
    gc.collect()
    if args.device.startswith("cuda"):
      torch.cuda.empty_cache()
      torch.cuda.reset_peak_memory_stats()
  samples = args.num_envs * args.num_steps
  total = [r["returns_s"] + r["update_s"] for r in rows]
  mean = {k: statistics.fmean(r[k] for r in rows) for k in rows[0]}
  s_per_update = statistics.fmean(total)
  result = {
    "config": config,
    "num_envs": args.num_envs,
    "num_steps_per_env": args.num_steps,
    "samples": samples,
    "device": args.device,
    "repeats": args.repeats,
    "s_per_update": s_per_update,
    "s_per_update_min": min(total),
    "samples_per_s": samples / s_per_update,
    "returns_s": mean["returns_s"],
    "ppo_s": mean["update_s"] - mean["amp_s"],
    "amp_s": mean["amp_s"],
    "amp_fraction": mean["amp_s"] / s_per_update,
    "build_s": build_s,
    "peak_cuda_bytes": peak,
  }
  print(
    f"{config}: {s_per_update:.3f} s/update, {result['samples_per_s']:,.0f} samples/s",
    flush=True,
  )
  return result


def iteration_share(args: argparse.Namespace) -> dict:
  """Collection / learning time per iteration of a real teacher run (`run_training`)."""
  from rsl_rl.utils import logger as rsl_logger

  from cwi.learning.discriminator import AmpStyle
  from cwi.learning.options import TrainOptions
  from cwi.scripts.train import run_training

  times: list[dict] = []
  amp_time = [0.0]
  original_log, original_amp_update = rsl_logger.Logger.log, AmpStyle.update

  @functools.wraps(original_log)
  def log(self, *a, **kw):
    times.append({"collect_s": kw["collect_time"], "learn_s": kw["learn_time"], "amp_s": 0.0})
    times[-1]["amp_s"], amp_time[0] = amp_time[0], 0.0
    return original_log(self, *a, **kw)

  @functools.wraps(original_amp_update)
  def amp_update(self, *a, **kw):
    _sync(args.device)
    start = time.perf_counter()
    out = original_amp_update(self, *a, **kw)
    _sync(args.device)
    amp_time[0] += time.perf_counter() - start
    return out

  options = TrainOptions(
    num_envs=args.share_num_envs,
    max_iterations=args.share_iterations,
    num_steps_per_env=args.num_steps,
    device=args.device,
    log_root=str(args.share_log_root),
  )
  quiet = contextlib.nullcontext() if args.verbose else contextlib.redirect_stdout(io.StringIO())
  rsl_logger.Logger.log, AmpStyle.update = log, amp_update
  start = time.perf_counter()
  try:
    with quiet:
      run_training(options, log=lambda _: None)
  finally:
    rsl_logger.Logger.log, AmpStyle.update = original_log, original_amp_update
  wall_s = time.perf_counter() - start
  # The first iteration carries one-off costs (Warp kernel compilation, first allocations).
  steady = times[1:] if len(times) > 1 else times
  collect = statistics.fmean(t["collect_s"] for t in steady)
  learn = statistics.fmean(t["learn_s"] for t in steady)
  amp = statistics.fmean(t["amp_s"] for t in steady)
  result = {
    "task": "Cwi-Teacher-Oli",
    "num_envs": options.num_envs,
    "num_steps_per_env": options.num_steps_per_env,
    "iterations": options.max_iterations,
    "device": args.device,
    "iterations_averaged": len(steady),
    "collect_s": collect,
    "learn_s": learn,
    "amp_s": amp,
    "learn_share": learn / (collect + learn),
    "amp_share": amp / (collect + learn),
    "target_share": TARGET_SHARE,
    "env_steps_per_s": options.num_envs * options.num_steps_per_env / (collect + learn),
    "wall_s": wall_s,
    "per_iteration": times,
  }
  return result


def _print_table(rows: list[dict]) -> None:
  head = (
    f"{'config':8} {'samples':>8} {'device':>7} {'s/update':>9} {'samples/s':>11} "
    f"{'returns s':>9} {'ppo s':>8} {'amp s':>8} {'amp %':>6}"
  )
  print(head)
  print("-" * len(head))
  for r in rows:
    print(
      f"{r['config']:8} {r['samples']:>8} {r['device']:>7} {r['s_per_update']:>9.3f} "
      f"{r['samples_per_s']:>11,.0f} {r['returns_s']:>9.4f} {r['ppo_s']:>8.3f} "
      f"{r['amp_s']:>8.3f} {100 * r['amp_fraction']:>6.1f}"
    )


def main() -> dict:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--num-envs", type=int, help="default 4096 on cuda, 256 on cpu")
  parser.add_argument("--num-steps", type=int, default=24, help="num_steps_per_env")
  parser.add_argument("--repeats", type=int, default=3, help="timed updates per configuration")
  parser.add_argument("--warmup", type=int, default=1, help="untimed updates before timing")
  parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
  parser.add_argument("--device", default="cpu", help="cpu or cuda:0")
  parser.add_argument("--out", type=Path, help="write the results as JSON here")
  parser.add_argument(
    "--iteration-share",
    action="store_true",
    help="also run a short teacher training (run_training) and report learn / (collect + learn)",
  )
  parser.add_argument("--share-num-envs", type=int, help="default 4096 on cuda, 64 on cpu")
  parser.add_argument("--share-iterations", type=int, default=3)
  parser.add_argument("--share-log-root", type=Path, default=Path("/tmp/learner_bench_logs"))
  parser.add_argument("--verbose", action="store_true", help="keep the training run's output")
  parser.add_argument(
    "--torch-threads",
    type=int,
    help="torch.set_num_threads (CPU); 1 gives steadier figures on a small shared machine",
  )
  parser.add_argument("--amp-batch-size", type=int, help="windows per discriminator step")
  parser.add_argument("--amp-update-steps", type=int, help="discriminator steps per update")
  parser.add_argument("--num-mini-batches", type=int, help="PPO mini-batches per epoch")
  parser.add_argument("--num-learning-epochs", type=int, help="PPO epochs per update")
  args = parser.parse_args()
  for key in ("num_mini_batches", "num_learning_epochs"):
    if getattr(args, key) is not None:
      PPO_OVERRIDES[key] = getattr(args, key)
  for key in ("batch_size", "update_steps"):
    if getattr(args, f"amp_{key}") is not None:
      AMP_OVERRIDES[key] = getattr(args, f"amp_{key}")
  cuda = args.device.startswith("cuda")
  if args.num_envs is None:
    args.num_envs = 4096 if cuda else 256
  if args.share_num_envs is None:
    args.share_num_envs = 4096 if cuda else 64
  if cuda and not torch.cuda.is_available():
    parser.error(f"--device {args.device}: no CUDA device is available")
  if args.repeats < 1 or args.warmup < 0:
    parser.error("--repeats must be >= 1 and --warmup >= 0")
  if args.torch_threads:
    torch.set_num_threads(args.torch_threads)

  rows = [run_config(c, args) for c in args.configs]
  result: dict = {
    "device": args.device,
    "device_name": torch.cuda.get_device_name(args.device) if cuda else None,
    "torch_threads": torch.get_num_threads(),
    "num_envs": args.num_envs,
    "amp_overrides": dict(AMP_OVERRIDES),
    "num_steps_per_env": args.num_steps,
    "configs": rows,
  }
  print()
  _print_table(rows)
  print(
    f"torch threads {result['torch_threads']}; s/update = compute_returns + update(); "
    "ppo = update - amp.update"
  )
  if args.iteration_share:
    share = iteration_share(args)
    result["iteration_share"] = share
    print(
      f"\niteration share ({share['task']}, {share['num_envs']} envs x "
      f"{share['num_steps_per_env']} steps, {args.device}, mean of {share['iterations_averaged']} "
      f"of {share['iterations']} iterations): collect {share['collect_s']:.3f} s, learn "
      f"{share['learn_s']:.3f} s (amp {share['amp_s']:.3f} s) -> learn share "
      f"{100 * share['learn_share']:.1f} % (target <= {100 * TARGET_SHARE:.0f} % at 4096 envs "
      f"on a GPU{'' if cuda else '; a CPU run is not comparable'})"
    )
  if args.out:
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"\nwrote {args.out}")
  return result


if __name__ == "__main__":
  main()
