"""`cwi teleop --source keyboard` on a real terminal (a pseudo-terminal): keys typed at it, read in
cbreak mode, step the commands the loop prints."""

from __future__ import annotations

import os
import re
import select
import sys
import time

import pytest

pty = pytest.importorskip("pty", reason="needs POSIX pseudo-terminals")


def test_keys_typed_at_the_terminal_step_the_commands() -> None:
  cmd = [sys.executable, "-m", "cwi.cli", "teleop", "--robot", "oli", "--source", "keyboard"]
  cmd += ["--duration-s", "3", "--print-every-s", "0.25"]
  pid, fd = pty.fork()
  if pid == 0:  # the child: the CLI on the terminal's slave side
    os.execv(cmd[0], cmd)
  out, typed, start = b"", False, time.monotonic()
  try:
    while time.monotonic() - start < 90:
      ready, _, _ = select.select([fd], [], [], 0.1)
      if ready:
        try:
          chunk = os.read(fd, 4096)
        except OSError:  # the child closed the terminal
          break
        if not chunk:
          break
        out += chunk
      if not typed and b"keyboard:" in out:
        os.write(fd, b"www")  # three steps of +0.1 m/s
        typed = True
  finally:
    _, status = os.waitpid(pid, 0)
  text = out.decode(errors="replace")
  assert os.waitstatus_to_exitcode(status) == 0, text[-2000:]
  speeds = [float(v) for v in re.findall(r"loco \[\s*([-\d.]+)", text)]
  assert speeds and speeds[0] == 0.0 and speeds[-1] == pytest.approx(0.3), text[-2000:]
