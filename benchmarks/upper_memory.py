"""An AMASS-size upper-body library (7 M frames, synthetic values) on disk, loaded for the env
and sampled: peak memory of the process and lookup speed (run: python benchmarks/upper_memory.py).

The library files are written in M_u's real format (the layout and manifest of a small library
built by the real pipeline, with 7,000 clips of 1,000 frames of random values), so what is
measured is the loader (`cwi.env.reference.UpperReference`) and the sampler, not the builder.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def write_library(template: Path, out: Path, clips: int, frames_per_clip: int) -> None:
  manifest = json.loads((template / "manifest.json").read_text())
  total = clips * frames_per_clip
  rng = np.random.default_rng(0)
  for name, info in manifest["features"].items():
    shape = (total, *info["shape"])
    array = np.lib.format.open_memmap(out / f"{name}.npy", mode="w+", dtype=np.float16, shape=shape)
    block = rng.normal(scale=0.3, size=(frames_per_clip * 100, *info["shape"])).astype(np.float16)
    for start in range(0, total, len(block)):
      array[start : start + len(block)] = block[: total - start]
    array.flush()
    del array
  n_train = int(clips * 0.85)
  offsets = np.arange(clips + 1, dtype=np.int64) * frames_per_clip
  np.save(out / "clip_offsets.npy", offsets)
  np.save(out / "clip_names.npy", np.array([f"clip_{i:05d}" for i in range(clips)]))
  np.save(out / "fps.npy", np.full(clips, 50.0, dtype=np.float32))
  manifest.update(
    num_clips=clips,
    num_frames=total,
    clips=[],
    split={
      **manifest["split"],
      "train": {"clips": [0, n_train], "frames": [0, int(offsets[n_train])]},
      "eval": {"clips": [n_train, clips], "frames": [int(offsets[n_train]), total]},
    },
  )
  (out / "manifest.json").write_text(json.dumps(manifest))


def load_and_sample(library: Path, num_envs: int) -> None:
  """In a fresh process (so its peak memory is the loader's, not the writer's page cache)."""
  from cwi.env.reference import UpperReference
  from cwi.env.sampling import AdaptiveFrameSampler

  start = time.perf_counter()
  ref = UpperReference(library, split="train")
  sampler = AdaptiveFrameSampler(ref.clip_offsets, fps=50.0)
  loaded = time.perf_counter() - start
  frames = sampler.sample(num_envs)
  start = time.perf_counter()
  for _ in range(100):
    ref.frames(frames)
    frames, ended = ref.advance(frames)
    frames[ended] = sampler.sample(int(ended.sum()))
  step = (time.perf_counter() - start) / 100
  peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
  device_gb = ref.num_frames * ref.bytes_per_frame / 1e9
  print(
    f"train split {ref.num_frames:,} frames: {device_gb:.2f} GB on the device "
    f"({ref.bytes_per_frame} B/frame), loaded in {loaded:.0f} s; peak memory of the process "
    f"{peak:.2f} GB (limit 3 GB); lookup + advance for {num_envs} envs: {step * 1e3:.1f} ms per "
    f"step (CPU)"
  )


def main() -> None:
  from cwi.env.data import ensure_synthetic_dataset

  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--clips", type=int, default=7000)
  parser.add_argument("--frames-per-clip", type=int, default=1000)
  parser.add_argument("--num-envs", type=int, default=4096)
  parser.add_argument("--load", type=Path, help=argparse.SUPPRESS)
  args = parser.parse_args()
  if args.load:
    load_and_sample(args.load, args.num_envs)
    return
  template = ensure_synthetic_dataset("oli") / "upper"
  with tempfile.TemporaryDirectory() as tmp:
    lib = Path(tmp) / "upper"
    lib.mkdir()
    start = time.perf_counter()
    write_library(template, lib, args.clips, args.frames_per_clip)
    disk = sum(f.stat().st_size for f in lib.iterdir()) / 1e9
    print(
      f"wrote {args.clips * args.frames_per_clip:,} frames ({disk:.2f} GB on disk) in "
      f"{time.perf_counter() - start:.0f} s"
    )
    cmd = [sys.executable, __file__, "--load", str(lib), "--num-envs", str(args.num_envs)]
    subprocess.run(cmd, check=True)


if __name__ == "__main__":
  main()
