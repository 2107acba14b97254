"""Offscreen video of a `cwi sim2sim` run: MuJoCo's renderer to an MP4 or to PNG frames."""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np


def write_png(path: Path, rgb: np.ndarray) -> None:
  """An (H, W, 3) uint8 image as PNG with the standard library only (no imaging dependency)."""
  h, w, _ = rgb.shape
  raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

  def chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

  header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
  png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6))
  path.write_bytes(png + chunk(b"IEND", b""))


def make_renderer(model, width: int, height: int):
  """mujoco.Renderer, or a RuntimeError saying what to set. mujoco picks its GL backend when it
  is imported (from MUJOCO_GL; glfw by default, which needs a display); when MUJOCO_GL is unset
  and there is no display, EGL is tried before giving up."""
  import mujoco

  model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
  model.vis.global_.offheight = max(model.vis.global_.offheight, height)
  try:
    return mujoco.Renderer(model, height, width)
  except Exception as first:
    error = first
  if not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY"):
    try:
      from mujoco import egl
      from mujoco.rendering.classic import gl_context

      gl_context.GLContext = egl.GLContext
      return mujoco.Renderer(model, height, width)
    except Exception as second:
      error = second
  raise RuntimeError(
    f"offscreen rendering is not available ({type(error).__name__}: {error}); on a machine "
    "without a display set MUJOCO_GL=egl (GPU or Mesa) or MUJOCO_GL=osmesa before running"
  )


class VideoOut:
  """Frames to an MP4 (imageio + ffmpeg) or to numbered PNGs in a folder."""

  def __init__(self, target: str, fps: float, log: Callable[[str], None]) -> None:
    path = Path(target)
    self.writer = None
    self.folder: Path | None = None
    self.frames = 0
    if path.suffix.lower() == ".mp4":
      try:
        import imageio.v2 as imageio

        path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = imageio.get_writer(str(path), fps=fps, macro_block_size=1)
        self.path = path
        return
      except Exception as err:
        self.folder = path.with_suffix("")
        log(f"note: cannot write MP4 ({type(err).__name__}: {err}); PNG frames in {self.folder}")
    self.folder = self.folder or path
    self.folder.mkdir(parents=True, exist_ok=True)
    self.path = self.folder

  def add(self, rgb: np.ndarray) -> None:
    if self.writer is not None:
      self.writer.append_data(rgb)
    else:
      assert self.folder is not None
      write_png(self.folder / f"frame_{self.frames:05d}.png", rgb)
    self.frames += 1

  def close(self) -> None:
    if self.writer is not None:
      self.writer.close()


def open_video(model, base_body: int, target: str, fps: float, size: tuple[int, int], log):
  """(VideoOut, renderer, camera): frames of `model` with a camera tracking `base_body`."""
  import mujoco

  width, height = size
  renderer = make_renderer(model, width, height)
  camera = mujoco.MjvCamera()
  camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
  camera.trackbodyid = base_body
  camera.distance, camera.azimuth, camera.elevation = 3.0, 135.0, -15.0
  return VideoOut(target, fps, log), renderer, camera


def rendering_error() -> str | None:
  """None when MuJoCo can render offscreen here (with this process's MUJOCO_GL), else why not.
  Probed in a child process: a failed GL backend can abort the process that tries it (glfw
  without a display, then EGL, aborts in libc++ here)."""
  import subprocess
  import sys

  probe = "from cwi.deploy.video import make_renderer; import mujoco; "
  probe += "make_renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 16, 16).close()"
  try:
    done = subprocess.run(
      [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=False
    )
  except (OSError, subprocess.TimeoutExpired) as err:
    return f"the rendering probe did not run ({type(err).__name__}: {err})"
  if done.returncode == 0:
    return None
  lines = [line for line in done.stderr.splitlines() if line.strip()]
  return lines[-1] if lines else f"the rendering probe exited with {done.returncode}"
