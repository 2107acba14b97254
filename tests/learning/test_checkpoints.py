"""`cwi train`'s checkpoints and run folders: a damaged, crafted or mismatched `--resume` /
`--teacher` checkpoint is one line (exit 2) and leaves no folder; a run's facts (robot, dataset,
task) come from the run it resumes or distils, a contradicting flag names both; a full disk
leaves no temporary file; a replay file that does not fit its checkpoint is named; Ctrl-C saves a
last checkpoint (exit 130); a NaN stop exits 3; run folders are never shared."""

from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from mjlab.rl import MjlabOnPolicyRunner

from cwi.checkpoints import CheckpointError, load_checkpoint
from cwi.cli import main
from cwi.learning.discriminator import AmpStyle
from cwi.learning.options import TrainOptions
from cwi.learning.runner import CheckpointWriteError, CwiRunner
from cwi.scripts import train
from tests.test_runs import crafted_checkpoint


def _fake_run(folder: Path, task: str, **options) -> Path:
  """A run folder with a (safe, empty) checkpoint and a summary.json of `task` and `options`."""
  folder.mkdir(parents=True)
  torch.save({"actor_state_dict": {}, "critic_state_dict": {}, "iter": 0}, folder / "model_0.pt")
  (folder / "summary.json").write_text(json.dumps({"task": task, "options": options}))
  return folder / "model_0.pt"


def _train_cli(tmp_path: Path, stage: str, *flags: str) -> list[str]:
  return ["train", stage, "--log-root", str(tmp_path / "logs"), "--num-envs", "4", *flags]


def _one_line_error(capsys) -> str:
  err = capsys.readouterr().err.strip()
  assert "Traceback" not in err and "\n" not in err and "\x1b" not in err, err
  return err


def _no_run_folder(tmp_path: Path) -> bool:
  logs = tmp_path / "logs"
  return not logs.exists() or not any(p.is_dir() for p in logs.glob("*/*"))


@pytest.mark.parametrize("damage", ["empty", "truncated", "garbage"])
@pytest.mark.parametrize("flag", ["--resume", "--teacher"])
def test_a_damaged_checkpoint_is_one_line_and_leaves_no_folder(
  tmp_path, capsys, oli_teacher_run, flag, damage
) -> None:
  bad = tmp_path / "model_0.pt"
  whole = oli_teacher_run.checkpoint.read_bytes()
  content = {"empty": b"", "truncated": whole[: len(whole) // 3], "garbage": b"\x1b[2J\xff" * 99}
  bad.write_bytes(content[damage])
  stage = "teacher" if flag == "--resume" else "student"
  assert main(_train_cli(tmp_path, stage, flag, str(bad))) == 2
  err = _one_line_error(capsys)
  assert err.startswith(f"error: {flag}: {bad}") and _no_run_folder(tmp_path)


@pytest.mark.parametrize("flag", ["--resume", "--teacher"])
def test_a_crafted_checkpoint_is_refused_before_it_runs(tmp_path, capsys, flag) -> None:
  path, marker = crafted_checkpoint(tmp_path)
  stage = "teacher" if flag == "--resume" else "student"
  assert main(_train_cli(tmp_path, stage, flag, str(path))) == 2
  assert "refused" in _one_line_error(capsys) and not marker.exists()
  assert _no_run_folder(tmp_path)


def test_a_student_checkpoint_given_to_the_teachers_resume_is_named(tmp_path, capsys) -> None:
  student = _fake_run(tmp_path / "student", "Cwi-Student-Oli", robot="oli", variant="deploy")
  assert main(_train_cli(tmp_path, "teacher", "--resume", str(student))) == 2
  err = _one_line_error(capsys)
  assert "Cwi-Student-Oli" in err and "Cwi-Teacher-Oli" in err and _no_run_folder(tmp_path)
  assert main(_train_cli(tmp_path, "student", "--teacher", str(student))) == 2
  assert "not of a teacher run" in _one_line_error(capsys)


def test_a_checkpoint_that_does_not_fit_the_learner_leaves_no_folder(
  tmp_path, capsys, oli_dataset, oli_teacher_run
) -> None:
  # Without its summary.json nothing says it is a teacher's: it is read, and does not fit.
  orphan = tmp_path / "orphan" / "model_0.pt"
  orphan.parent.mkdir()
  shutil.copy(oli_teacher_run.checkpoint, orphan)
  flags = ["--resume", str(orphan), "--distillation", "rl", "--dataset", str(oli_dataset)]
  assert main(_train_cli(tmp_path, "student", *flags, "--max-iterations", "1")) == 2
  err = _one_line_error(capsys)
  assert f"{orphan}: does not fit this run's learner" in err and _no_run_folder(tmp_path)


class Built(Exception):
  """Raised by the stubbed env cfg: the run got as far as building its task."""


@pytest.fixture
def built_task(monkeypatch) -> list[tuple]:
  """What `run_training` builds (robot, variant, dataset), stopped right there."""
  calls: list[tuple] = []

  def make_env_cfg(robot, variant, dataset, num_envs, **_):
    calls.append((robot, variant, dataset))
    raise Built

  monkeypatch.setattr(train, "make_env_cfg", make_env_cfg)
  return calls


def test_a_student_takes_robot_and_dataset_from_its_teachers_run(tmp_path, built_task) -> None:
  teacher = _fake_run(
    tmp_path / "g1", "Cwi-Teacher-G1", robot="g1", dataset="/data/g1", method="cwi", amp="dual"
  )
  with pytest.raises(Built):
    train.run_training(TrainOptions(stage="student", teacher=str(teacher), num_envs=2))
  assert built_task == [("g1", "student", "/data/g1")]


def test_a_flag_that_contradicts_the_teachers_run_names_both(tmp_path, built_task) -> None:
  teacher = _fake_run(tmp_path / "oli", "Cwi-Teacher-Oli", robot="oli", dataset="/data/oli")
  options = TrainOptions(stage="student", teacher=str(teacher), robot="g1", num_envs=2)
  with pytest.raises(ValueError, match=r"--robot g1 contradicts --teacher .* has robot oli"):
    train.run_training(options)
  options = TrainOptions(stage="student", teacher=str(teacher), dataset="/data/other")
  with pytest.raises(ValueError, match=r"--dataset /data/other contradicts .* dataset /data/oli"):
    train.run_training(options)
  assert built_task == []


def test_a_resumed_run_keeps_its_task_and_method(tmp_path, built_task) -> None:
  run = _fake_run(
    tmp_path / "joint", "Cwi-Student-Oli-Joint", robot="oli", variant="joint", method="no-distill"
  )
  with pytest.raises(Built):
    train.run_training(TrainOptions(stage="student", resume=str(run), num_envs=2))
  assert built_task == [("oli", "student_joint", "")]


def test_run_folders_are_never_shared(tmp_path) -> None:
  first = train.new_run_dir(tmp_path / "exp", "2026-01-01_00-00-00_x")
  second = train.new_run_dir(tmp_path / "exp", "2026-01-01_00-00-00_x")
  assert first != second and first.is_dir() and second.name == "2026-01-01_00-00-00_x-2"


def _bare_runner() -> CwiRunner:
  """A CwiRunner with just what `save` reads (no env, no learner)."""
  runner = CwiRunner.__new__(CwiRunner)
  manager = SimpleNamespace(active_terms=[])
  runner.cfg = {"actor": {"class_name": "rsl_rl.models:MLPModel"}}
  runner.env = SimpleNamespace(unwrapped=SimpleNamespace(command_manager=manager))
  return runner


@pytest.mark.parametrize(
  "failure", [OSError(errno.ENOSPC, "No space left on device"), RuntimeError("file write failed")]
)
def test_a_full_disk_leaves_no_temporary_file(tmp_path, monkeypatch, failure) -> None:
  def save(self, path, infos=None):
    Path(path).write_bytes(b"PK\x03\x04 half a checkpoint")
    raise failure

  monkeypatch.setattr(MjlabOnPolicyRunner, "save", save)
  path = tmp_path / "model_7.pt"
  with pytest.raises(CheckpointWriteError, match=r"could not write checkpoint .*model_7\.pt"):
    _bare_runner().save(str(path))
  assert list(tmp_path.iterdir()) == []


def test_a_full_disk_during_training_is_one_line(tmp_path, capsys, monkeypatch, oli_dataset):
  def save(self, path, infos=None):
    Path(path).write_bytes(b"PK\x03\x04")
    raise OSError(errno.ENOSPC, "No space left on device")

  monkeypatch.setattr(MjlabOnPolicyRunner, "save", save)
  flags = ["--dataset", str(oli_dataset), "--max-iterations", "1", "--num-steps-per-env", "4"]
  assert main(_train_cli(tmp_path, "teacher", *flags)) == 1
  err = _one_line_error(capsys)
  assert "No space left on device" in err and not list((tmp_path / "logs").rglob("*.tmp"))


def _stop_third_update(monkeypatch, error: BaseException) -> None:
  from cwi.learning.mc_ppo import MultiCriticPPO

  update = MultiCriticPPO.update

  def stopping(self, *args, **kwargs):
    if self.iteration >= 2:
      raise error
    return update(self, *args, **kwargs)

  monkeypatch.setattr(MultiCriticPPO, "update", stopping)


def _small(tmp_path: Path, oli_dataset: Path) -> list[str]:
  flags = ["--dataset", str(oli_dataset), "--max-iterations", "3", "--num-steps-per-env", "4"]
  return _train_cli(tmp_path, "teacher", *flags, "--save-interval", "10")


def test_ctrl_c_saves_a_last_checkpoint_and_exits_130(tmp_path, capsys, monkeypatch, oli_dataset):
  _stop_third_update(monkeypatch, KeyboardInterrupt())
  assert main(_small(tmp_path, oli_dataset)) == 130
  err = _one_line_error(capsys)
  (run,) = (tmp_path / "logs").glob("*/*")
  # rsl_rl saved iteration 0 (save interval 10); the interrupt saved iteration 1, the last done.
  assert err.startswith("interrupted: ") and f"{run / 'model_1.pt'}" in err
  assert load_checkpoint(run / "model_1.pt")["cwi_iteration"] == 2
  summary = json.loads((run / "summary.json").read_text())
  assert summary["stopped"] == "interrupted" and summary["iterations"] == 2
  assert summary["checkpoint"] == str(run / "model_1.pt")


def test_ctrl_c_on_another_rank_names_rank_0_as_the_writer(
  tmp_path, capsys, monkeypatch, oli_dataset
):
  """Under torchrun every rank got Ctrl-C, and rank 1 said "no checkpoint was written; run
  /tmp/cwi-..." (its removed scratch folder) beside rank 0's saved checkpoint."""
  from cwi.learning.distributed import Ranks

  monkeypatch.setattr("cwi.scripts.train.ranks_from_env", lambda: Ranks(2, 1, 1))
  monkeypatch.setattr("tempfile.tempdir", str(tmp_path / "scratch"))
  (tmp_path / "scratch").mkdir()
  _stop_third_update(monkeypatch, KeyboardInterrupt())
  saved: list[str] = []
  save = CwiRunner.save
  monkeypatch.setattr(
    CwiRunner, "save", lambda r, path, infos=None: saved.append(path) or save(r, path, infos)
  )
  assert main(_small(tmp_path, oli_dataset)) == 130
  err = _one_line_error(capsys)
  assert err == "interrupted: training interrupted on rank 1 (rank 0 saves the run)"
  # Its interrupt writes nothing (a checkpoint and 0.5 GB of replay buffers, then removed).
  # (model_0 is rsl_rl's loop's: this runner is not really distributed, so its logger writes.)
  assert [Path(p).name for p in saved] == ["model_0.pt"]
  assert not list((tmp_path / "scratch").iterdir()) and not (tmp_path / "logs").exists()


def test_a_nan_stop_has_its_own_exit_code(tmp_path, capsys, monkeypatch, oli_dataset) -> None:
  _stop_third_update(monkeypatch, FloatingPointError("non-finite loss at update 2"))
  assert main(_small(tmp_path, oli_dataset)) == 3
  assert "non-finite loss" in _one_line_error(capsys)
  (run,) = (tmp_path / "logs").glob("*/*")
  assert json.loads((run / "summary.json").read_text())["stopped"] == "non-finite loss at update 2"


def test_a_replay_file_that_does_not_fit_its_checkpoint_is_named(tmp_path) -> None:
  expert = {k: (lambda n: torch.zeros(n, 6)) for k in ("walk", "squat")}
  amp = AmpStyle("dual", 6, expert, buffer_capacity=8)
  amp.buffers["walk"].insert(torch.ones(3, 6))
  runner = _bare_runner()
  runner.alg, runner.device = SimpleNamespace(amp=amp), "cpu"
  checkpoint, replay = tmp_path / "model_4.pt", tmp_path / "model_4.replay.pt"
  torch.save({"iteration": 3, **amp.replay_state_dict()}, replay)
  with pytest.raises(CheckpointError, match=r"model_4\.replay\.pt: field 'iteration': 3, .*4"):
    runner._load_replay(checkpoint, {"iter": 4})
  state = amp.replay_state_dict()
  del state["buffers"]["squat"]
  torch.save({"iteration": 4, **state}, replay)
  with pytest.raises(CheckpointError, match=r"field 'buffers': expected \['squat', 'walk'\]"):
    runner._load_replay(checkpoint, {"iter": 4})
  replay.write_bytes(b"PK\x03\x04 half a file")
  with pytest.raises(CheckpointError, match=r"model_4\.replay\.pt"):
    runner._load_replay(checkpoint, {"iter": 4})
  # The one that fits refills the buffers.
  torch.save({"iteration": 4, **amp.replay_state_dict()}, replay)
  fresh = AmpStyle("dual", 6, expert, buffer_capacity=8)
  runner.alg = SimpleNamespace(amp=fresh)
  note = runner._load_replay(checkpoint, {"iter": 4})
  assert note == "replay buffers restored from model_4.replay.pt (walk 3, squat 0 windows)"
  assert torch.equal(fresh.buffers["walk"].latest(8), torch.ones(3, 6))
