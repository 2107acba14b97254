"""Import rules: what importing a piece of cwi pulls in (fresh interpreters, so nothing else in the
test process has imported it before)."""

from __future__ import annotations

import os
import subprocess
import sys


def _run(code: str) -> str:
  done = subprocess.run(
    [sys.executable, "-W", "ignore", "-c", code], capture_output=True, text=True, timeout=300
  )
  assert done.returncode == 0, done.stderr[-2000:]
  return done.stdout.strip()


def test_the_package_and_the_robot_list_import_nothing_heavy() -> None:
  out = _run(
    "import sys, cwi, cwi.robots\n"
    "names = cwi.robots.robot_names()\n"
    "print(names, sorted(m for m in ('mjlab', 'torch', 'warp') if m in sys.modules))"
  )
  assert out == "('oli', 'g1') []"


def test_mjlab_lists_the_cwi_tasks_when_imported_first() -> None:
  """mjlab's own train / play: `import mjlab` loads our entry point, which registers."""
  out = _run(
    "import mjlab\nfrom mjlab.tasks.registry import list_tasks\n"
    "print(sorted(t for t in list_tasks() if t.startswith('Cwi-')))"
  )
  assert "Cwi-Teacher-Oli" in out and "Cwi-Student-G1-Joint" in out


def test_a_cwi_module_may_be_what_imports_mjlab_first() -> None:
  """mjlab's first import in the middle of a cwi module's (here the robot spec's, then G1's) must
  not import that half-initialised module again through the entry point."""
  out = _run(
    "import cwi.robots.spec\n"
    "from cwi.robots import get_robot\n"
    "get_robot('g1')\n"
    "from cwi.tasks.registry import task_id\n"
    "from mjlab.tasks.registry import list_tasks\n"
    "print(task_id('g1', 'teacher') in list_tasks())"
  )
  assert out == "True"


def test_the_cli_imports_neither_torch_nor_mjlab() -> None:
  """`cwi --help` and `cwi robots list` start in well under a second: every command's options
  are light, and a command imports what it needs when it runs."""
  out = _run(
    "import sys\nfrom cwi.cli import main\n"
    "assert main(['robots', 'list']) == 0\n"
    "print(sorted(m for m in ('mjlab', 'torch', 'warp') if m in sys.modules))"
  )
  assert out.splitlines()[-1] == "[]"


def test_warp_is_quiet_by_default_and_verbose_on_request() -> None:
  """cwi sets MJLAB_WARP_QUIET unless --verbose; importing mjlab then lowers Warp's log level (its
  kernel load / compile lines), as mjlab's flag means."""
  code = (
    "import os, sys\nfrom cwi.cli import quiet_by_default\n"
    "argv = quiet_by_default(sys.argv[1:])\n"
    "import mjlab, warp\n"
    "print(argv, os.environ['MJLAB_WARP_QUIET'], warp.config.log_level <= warp.LOG_INFO)"
  )
  for args, expected in (([], "[] 1 False"), (["train", "--verbose"], "['train'] 0 True")):
    done = subprocess.run(
      [sys.executable, "-W", "ignore", "-c", code, *args],
      capture_output=True,
      text=True,
      timeout=300,
      env={k: v for k, v in os.environ.items() if k != "MJLAB_WARP_QUIET"},
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == expected


def test_retargeting_to_oli_imports_neither_mjlab_nor_torch() -> None:
  """Reading Oli's spec and building its retargeting pipeline needs MuJoCo, not mjlab (whose
  import took the retarget parent about 5 s; measured 1.23x on the 16 CMU clips): the actuator
  and collision cfgs are built when an entity is. Nor torch (1.6 s more): the solver's forward
  kinematics is numpy (`KinematicTree`). G1's spec is mjlab's asset zoo."""
  out = _run(
    "import sys\nfrom cwi.robots import get_robot\n"
    "from cwi.retarget.pipeline import RetargetPipeline\n"
    "spec = get_robot('oli')\nRetargetPipeline('oli')\n"
    "print('mjlab' in sys.modules, 'torch' in sys.modules, len(spec.action_scale))\n"
    "spec.actuators\nprint('mjlab' in sys.modules)"
  )
  assert out.splitlines()[-2:] == ["False False 9", "True"]
