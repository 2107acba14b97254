"""`cwi.runs`: checkpoints are read weights-only (a crafted one is refused and its payload never
runs), damaged files and summaries are one line naming the file and what is wrong (no raw bytes or
escape sequences echoed), and the run-folder conventions (model_<it>.pt, summary.json,
.eval.json) with what a run fixes (task, robot, variant, method, dataset)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from cwi.checkpoints import CheckpointError, load_checkpoint, printable
from cwi.runs import TrainedRun, checkpoints_in, last_checkpoint, metrics_file, read_summary


def write_marker(path: str) -> None:
  """The crafted checkpoint's payload: proof that unpickling ran code."""
  Path(path).write_text("the payload ran")


class Payload:
  def __init__(self, marker: Path) -> None:
    self.marker = str(marker)

  def __reduce__(self):
    return (write_marker, (self.marker,))


def crafted_checkpoint(tmp_path: Path) -> tuple[Path, Path]:
  """A checkpoint that looks like rsl_rl's but runs `write_marker` when unpickled."""
  marker = tmp_path / "payload_ran"
  path = tmp_path / "model_0.pt"
  torch.save({"actor_state_dict": {}, "iter": 0, "infos": Payload(marker)}, path)
  return path, marker


def test_a_crafted_checkpoint_is_refused_and_its_payload_never_runs(tmp_path) -> None:
  path, marker = crafted_checkpoint(tmp_path)
  with pytest.raises(CheckpointError, match="refused") as err:
    load_checkpoint(path)
  assert not marker.exists()
  assert str(path) in str(err.value) and "write_marker" in str(err.value)
  # The file is what it claims to be: an unsafe load runs it (what `cwi eval` did).
  torch.load(path, weights_only=False)
  assert marker.read_text() == "the payload ran"


def test_a_cwi_style_checkpoint_loads(tmp_path) -> None:
  path = tmp_path / "model_3.pt"
  saved = {
    "actor_state_dict": {"mlp.0.weight": torch.ones(2, 2)},
    "iter": 3,
    "infos": {"cwi_actor_cfg": {"class_name": "rsl_rl.models:MLPModel", "hidden_dims": (8, 8)}},
  }
  torch.save(saved, path)
  loaded = load_checkpoint(path)
  assert loaded["iter"] == 3 and torch.equal(
    loaded["actor_state_dict"]["mlp.0.weight"], torch.ones(2, 2)
  )


@pytest.mark.parametrize(
  ("content", "expected"),
  [
    (b"", "empty file"),
    (b"\x1b[31mred\x1b[0m garbage \x00\xff\xfe" * 20, "not a readable PyTorch checkpoint"),
    (b"abc\n", "not a readable PyTorch checkpoint"),
    (None, "not a readable PyTorch checkpoint"),  # truncated: half of a real checkpoint
  ],
)
def test_damaged_checkpoints_are_one_line_naming_the_file(tmp_path, content, expected) -> None:
  path = tmp_path / "model_0.pt"
  if content is None:
    whole = tmp_path / "whole.pt"
    torch.save({"actor_state_dict": {"w": torch.zeros(64, 64)}}, whole)
    content = whole.read_bytes()[: whole.stat().st_size // 2]
  path.write_bytes(content)
  with pytest.raises(CheckpointError, match=expected) as err:
    load_checkpoint(path)
  message = str(err.value)
  assert message.startswith(str(path)) and "\n" not in message and "\x1b" not in message


def test_a_checkpoint_that_is_not_a_dict_is_refused(tmp_path) -> None:
  path = tmp_path / "model_0.pt"
  torch.save([1, 2], path)
  with pytest.raises(CheckpointError, match="holds a list"):
    load_checkpoint(path)
  with pytest.raises(FileNotFoundError, match=r"nope\.pt"):
    load_checkpoint(tmp_path / "nope.pt")


def test_printable_escapes_what_a_terminal_would_run() -> None:
  assert printable("a\x1b[2Jb\r\n\u202etxt\udcff é") == "a\\x1b[2Jb\\x0d\\x0a\\u202etxt\\udcff é"
  assert printable("x" * 10, limit=4) == "xxxx..."


def _run_folder(tmp_path: Path, summary: object, iterations=(0,)) -> Path:
  folder = tmp_path / "run"
  folder.mkdir(exist_ok=True)
  for it in iterations:
    torch.save({"actor_state_dict": {}, "iter": it}, folder / f"model_{it}.pt")
  if summary is not None:
    text = summary if isinstance(summary, str | bytes) else json.dumps(summary)
    (folder / "summary.json").write_bytes(text.encode() if isinstance(text, str) else text)
  return folder


@pytest.mark.parametrize(
  ("summary", "expected"),
  [
    ("{not json", "not valid JSON \\(line 1 column 2"),
    ("[1, 2]", "expected a JSON object, got list"),
    ({"task": 1.5}, "field 'task': expected a CWI task id .*got 1.5"),
    ({"task": "Cwi-Teacher-Oli", "options": {"robot": ["g1"]}}, "field 'options.robot'"),
    (b"\x1b]0;owned\x07\xff\xfe", "not UTF-8 text"),
    ('{"task": "\\u001b[31mCwi"}', "field 'task'"),
  ],
)
def test_a_bad_summary_names_its_file_and_field(tmp_path, summary, expected) -> None:
  folder = _run_folder(tmp_path, summary)
  with pytest.raises(CheckpointError, match=expected) as err:
    TrainedRun.open(folder / "model_0.pt")
  message = str(err.value)
  assert "summary.json" in message and "\x1b" not in message and "\x07" not in message


def test_the_run_folder_conventions(tmp_path) -> None:
  summary = {
    "task": "Cwi-Student-G1-Joint",
    "options": {"method": "hover", "dataset": "/data/g1", "robot": "g1"},
  }
  folder = _run_folder(tmp_path, summary, iterations=(10, 2, 9))
  (folder / "model_x.pt").write_bytes(b"")  # not a checkpoint name
  assert [p.name for p in checkpoints_in(folder)] == ["model_2.pt", "model_9.pt", "model_10.pt"]
  assert last_checkpoint(folder) == folder / "model_10.pt"
  assert metrics_file(folder / "model_10.pt") == folder / "model_10.eval.json"
  run = TrainedRun.open(folder / "model_9.pt")
  assert (run.task, run.robot, run.variant, run.stage) == (
    "Cwi-Student-G1-Joint",
    "g1",
    "student_joint",
    "student",
  )
  assert (run.method, run.dataset, run.iteration) == ("hover", "/data/g1", 9)
  assert (
    run.checkpoints() == checkpoints_in(folder) and run.metrics_file().name == "model_9.eval.json"
  )
  assert run.provenance()["iteration"] == 9 and len(run.provenance()["sha256_16"]) == 16
  assert read_summary(folder) == summary


def test_without_a_summary_the_task_must_be_given(tmp_path) -> None:
  folder = _run_folder(tmp_path, None)
  run = TrainedRun.open(folder / "model_0.pt")
  assert run.task is None and run.method == "cwi" and run.dataset == ""
  with pytest.raises(ValueError, match="--task"):
    run.require_task()
  assert TrainedRun.open(folder / "model_0.pt", task="Cwi-Teacher-Oli").robot == "oli"
  (folder / "summary.json").write_text('{"options": {"method": "hover"}}')
  run = TrainedRun.open(folder / "model_0.pt")
  assert run.method == "hover"
  with pytest.raises(ValueError, match=r"summary\.json has no field 'task'; pass --task"):
    run.require_task()
  with pytest.raises(CheckpointError, match="--task: field 'task': unknown CWI task"):
    TrainedRun.open(folder / "model_0.pt", task="Cwi-Nope")


@pytest.mark.parametrize(
  "command",
  [
    ["export", "--task", "Cwi-Teacher-Oli", "--out", "{out}", "--checkpoint", "{ckpt}"],
    ["play", "Cwi-Teacher-Oli", "--viewer", "none", "--steps", "1", "--checkpoint", "{ckpt}"],
  ],
)
def test_export_and_play_refuse_a_crafted_checkpoint(tmp_path, capsys, command) -> None:
  from cwi.cli import main

  path, marker = crafted_checkpoint(tmp_path)
  argv = [a.format(out=tmp_path / "out", ckpt=path) for a in command]
  assert main(argv) == 2
  err = capsys.readouterr().err.strip()
  assert err.startswith(f"error: {path}: refused") and "\n" not in err
  assert not marker.exists() and not (tmp_path / "out").exists()


def test_the_run_module_imports_nothing_heavy() -> None:
  """`cwi compare` and the CLI's help list runs without torch or mjlab."""
  import subprocess
  import sys

  code = "import sys, cwi.runs\nprint(sorted(m for m in ('mjlab', 'torch') if m in sys.modules))"
  done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
  assert done.returncode == 0 and done.stdout.strip() == "[]", done.stderr[-2000:]
