"""`cwi train`: one teacher iteration, then one student iteration on each Oli student task from
that teacher (CPU, a few envs), with what a run leaves behind; bad input is refused by name."""

from __future__ import annotations

import json

import pytest
import torch

from cwi.cli import main
from cwi.learning.build import TEACHER_ACTOR_CFG
from cwi.learning.options import CPU_AMP_BATCH_SIZE, TrainOptions
from cwi.scripts.train import run_training
from tests.helpers import small_run


def _options(tmp_path, dataset, **kw) -> TrainOptions:
  return small_run(tmp_path / "logs", dataset, **kw)


def _copy_with_options(tmp_path, teacher_run, **recorded) -> str:
  """A copy of the teacher run whose summary records `recorded` as its options; its checkpoint."""
  import shutil

  run = tmp_path / "run"
  shutil.copytree(teacher_run.run_dir, run)
  summary = json.loads((run / "summary.json").read_text())
  summary["options"].update(recorded)
  (run / "summary.json").write_text(json.dumps(summary))
  return str(run / teacher_run.checkpoint.name)


@pytest.fixture(scope="module")
def teacher_run(oli_teacher_run):
  return oli_teacher_run


def test_teacher_iteration_writes_a_complete_run(teacher_run) -> None:
  run = teacher_run.run_dir
  assert teacher_run.checkpoint.is_file()
  assert not list(run.glob("*.tmp"))
  assert (run / "params" / "env.yaml").is_file() and (run / "params" / "agent.yaml").is_file()
  summary = json.loads((run / "summary.json").read_text())
  assert summary["task"] == "Cwi-Teacher-Oli" and summary["iterations"] == 1
  saved = torch.load(teacher_run.checkpoint, weights_only=False)
  assert {"actor_state_dict", "critic_state_dict", "amp_state_dict"} <= set(saved)
  assert saved["infos"][TEACHER_ACTOR_CFG]["hidden_dims"]
  # The learner settings it used are recorded (a resume elsewhere continues with them).
  used = {k: summary["options"][k] for k in ("init_std", "lr_schedule", "amp_batch_size")}
  assert used == {"init_std": 1.0, "lr_schedule": "adaptive", "amp_batch_size": CPU_AMP_BATCH_SIZE}
  # One value head per group.
  last = [v for k, v in saved["critic_state_dict"].items() if k.endswith("weight")][-1]
  assert last.shape[0] == 3


@pytest.mark.parametrize("variant", ["deploy", "joint"])
def test_student_iteration_from_the_teacher(tmp_path, oli_dataset, teacher_run, variant) -> None:
  options = _options(tmp_path, oli_dataset, variant=variant, teacher=str(teacher_run.checkpoint))
  options.stage = "student"
  result = run_training(options, log=lambda _: None)
  saved = torch.load(result.checkpoint, weights_only=False)
  assert saved["cwi_iteration"] == 1
  # The style reward is the teacher's: its discriminators (normalisers included), frozen.
  teacher = torch.load(teacher_run.checkpoint, weights_only=False)["amp_state_dict"]
  for name, state in teacher["discriminators"].items():
    student = saved["amp_state_dict"]["discriminators"][name]
    assert state.keys() == student.keys()
    assert all(torch.equal(state[k], student[k]) for k in state), name
  task = "Cwi-Student-Oli" if variant == "deploy" else "Cwi-Student-Oli-Joint"
  assert json.loads((result.run_dir / "summary.json").read_text())["task"] == task


def test_bad_input_is_named(tmp_path, capsys) -> None:
  missing = tmp_path / "nope.pt"
  assert main(["train", "student", "--teacher", str(missing), "--num-envs", "2"]) == 2
  assert str(missing) in capsys.readouterr().err
  with pytest.raises(ValueError, match="--teacher"):
    run_training(TrainOptions(stage="student", num_envs=2, max_iterations=1), log=print)


def test_demo_runs_every_stage_and_writes_its_report(tmp_path, oli_dataset, monkeypatch) -> None:
  from cwi.demo import DemoOptions, run_demo

  # The demo builds (or finds) the cached synthetic dataset; point it at the session's.
  monkeypatch.setattr("cwi.env.data.ensure_synthetic_dataset", lambda robot: oli_dataset)
  options = DemoOptions(
    out=str(tmp_path / "demo"),
    num_envs=2,
    teacher_iterations=1,
    student_iterations=1,
    eval_episodes=2,
    eval_episode_s=0.2,
    shipped_policy=False,  # tests/deploy/test_sim2sim.py runs that stage
  )
  lines: list[str] = []
  report = run_demo(options, log=lines.append)
  out = tmp_path / "demo"
  assert json.loads((out / "report.json").read_text()) == report
  assert "p_err_mm" in (out / "report.txt").read_text()
  assert set(report["evaluation"]["metrics"]) >= {"SR", "p_err_mm", "v_err", "p_ee_mm"}
  assert (out / "student_eval.json").is_file()
  assert any(str(out / "report.txt") in line for line in lines)
  assert torch.load(report["student_checkpoint"], weights_only=False)["cwi_iteration"] == 1


def test_resume_continues_from_the_checkpoint(tmp_path, oli_dataset, teacher_run) -> None:
  options = _options(tmp_path, oli_dataset, resume=str(teacher_run.checkpoint))
  result = run_training(options, log=lambda _: None)
  saved = torch.load(result.checkpoint, weights_only=False)
  # The teacher run ended at iteration 0 (one iteration); the resumed one adds one more.
  assert saved["iter"] == 1 and saved["cwi_iteration"] == 2
  assert result.checkpoint.name == "model_1.pt"


def test_a_resume_refills_the_replay_buffers(tmp_path, oli_dataset) -> None:
  quiet = lambda _: None  # noqa: E731
  first = run_training(_options(tmp_path / "a", oli_dataset, max_iterations=2), log=quiet)
  # A checkpoint at each iteration; the replay buffers only beside the last.
  assert sorted(p.name for p in first.run_dir.glob("*.replay.pt")) == ["model_1.replay.pt"]
  saved = torch.load(first.run_dir / "model_1.replay.pt", weights_only=True)
  assert saved["iteration"] == 1 and set(saved["buffers"]) == {"walk", "squat"}
  assert sum(b["size"] for b in saved["buffers"].values()) > 0
  lines: list[str] = []
  resumed = run_training(
    _options(tmp_path / "b", oli_dataset, resume=str(first.checkpoint)), log=lines.append
  )
  assert any("replay buffers restored from model_1.replay.pt" in line for line in lines), lines
  after = torch.load(resumed.run_dir / "model_2.replay.pt", weights_only=True)["buffers"]
  for name, before in saved["buffers"].items():
    # The resumed run went on writing after the saved windows (the rings never wrapped here).
    assert torch.equal(after[name]["data"][: before["size"]], before["data"]), name
  assert sum(b["size"] for b in after.values()) > sum(b["size"] for b in saved["buffers"].values())
  lines.clear()
  older = str(first.run_dir / "model_0.pt")
  third = run_training(
    _options(tmp_path / "c", oli_dataset, resume=older, replay_file=False), log=lines.append
  )
  assert any("no model_0.replay.pt beside the checkpoint" in line for line in lines), lines
  assert third.checkpoint.is_file() and not list(third.run_dir.glob("*.replay.pt"))


@pytest.mark.parametrize(
  ("name", "stage"),
  [
    ("no-mc", "teacher"),
    ("single-amp", "teacher"),
    ("no-amp", "teacher"),
    ("no-amass-up", "teacher"),
    ("no-distill", "student"),
  ],
)
def test_each_ablation_trains(tmp_path, oli_dataset, name, stage) -> None:
  # Two iterations (the bar): the second update runs on what the first one changed.
  options = _options(tmp_path, oli_dataset, method=name, max_iterations=2)
  options.stage = stage
  result = run_training(options, log=lambda _: None)
  saved = torch.load(result.checkpoint, weights_only=False)
  summary = json.loads((result.run_dir / "summary.json").read_text())
  assert summary["options"]["method"] == name and result.run_dir.name.endswith(name)
  assert summary["iterations"] == 2 and saved["cwi_iteration"] == 2
  heads = [v for k, v in saved["critic_state_dict"].items() if k.endswith("weight")][-1].shape[0]
  # One value head per group that carries a reward: without AMP the style group has none.
  expected = {"no-mc": ["sum"], "no-amp": ["loco", "upper"]}.get(name, ["loco", "upper", "style"])
  assert heads == len(expected) and saved["cwi_value_heads"] == expected
  assert ("amp_state_dict" in saved) == (name != "no-amp")


def test_standing_starts_are_a_run_fact(tmp_path, oli_dataset, teacher_run) -> None:
  from cwi.scripts.train import from_checkpoint_runs, training_env_cfg

  standing = training_env_cfg(TrainOptions(dataset=str(oli_dataset), start_state="standing"))
  assert standing.commands["upper"].reset is None  # type: ignore[attr-defined]
  assert "upper_far" not in standing.terminations and "fall" in standing.terminations
  data = training_env_cfg(TrainOptions(dataset=str(oli_dataset), start_state="data"))
  assert data.commands["upper"].reset is not None and "upper_far" in data.terminations  # type: ignore[attr-defined]
  # A resume keeps the run's start states unless it is given others (the curriculum's next stage).
  checkpoint = _copy_with_options(tmp_path, teacher_run, start_state="standing")
  assert from_checkpoint_runs(TrainOptions(resume=checkpoint)).start_state == "standing"
  resumed = from_checkpoint_runs(TrainOptions(resume=checkpoint, start_state="data"))
  assert resumed.start_state == "data"


def test_a_student_starts_where_its_teacher_trained_unless_given(tmp_path, teacher_run) -> None:
  """A student of a standing-start teacher trained from the data's start states, where that
  teacher falls (docs/cpu_recipe.md section 9: 181 falls vs 70 from standing), unless the user
  remembered `--start-state standing`."""

  from cwi.scripts.train import from_checkpoint_runs

  teacher = _copy_with_options(tmp_path, teacher_run, start_state="standing")
  student = from_checkpoint_runs(TrainOptions(stage="student", teacher=teacher))
  assert student.start_state == "standing"
  given = from_checkpoint_runs(TrainOptions(stage="student", teacher=teacher, start_state="data"))
  assert given.start_state == "data"


def test_learner_options_reach_the_cfg_and_are_run_facts(tmp_path, teacher_run) -> None:
  from cwi.scripts.train import agent_cfg, from_checkpoint_runs

  cfg = agent_cfg(
    TrainOptions(
      init_std=0.3, learning_rate=2e-4, lr_schedule="fixed", entropy_coef=0.0, reference_bc=0.5
    )
  )
  assert cfg["algorithm"]["reference_bc"] == 0.5
  assert (
    cfg["actor"]["distribution_cfg"]["init_std"] == 0.3 and cfg["algorithm"]["entropy_coef"] == 0
  )
  assert cfg["algorithm"]["learning_rate"] == 2e-4 and cfg["algorithm"]["schedule"] == "fixed"
  default = agent_cfg(TrainOptions())
  assert default["actor"]["distribution_cfg"]["init_std"] == 1.0
  assert default["algorithm"]["schedule"] == "adaptive"
  assert default["algorithm"]["reference_bc"] == 0
  # The discriminators' batch: CPU_AMP_BATCH_SIZE on the CPU, the task's on a GPU, or as given.
  assert default["algorithm"]["amp"]["batch_size"] == CPU_AMP_BATCH_SIZE
  assert agent_cfg(TrainOptions(device="cuda:0"))["algorithm"]["amp"]["batch_size"] == 4096
  assert agent_cfg(TrainOptions(amp_batch_size=64))["algorithm"]["amp"]["batch_size"] == 64
  assert default["algorithm"]["amp"]["grad_penalty_weight"] == 10.0
  gp = agent_cfg(TrainOptions(amp_grad_penalty=100.0))["algorithm"]["amp"]
  assert gp["grad_penalty_weight"] == 100.0
  # A resume keeps the run's learner options unless given others.
  checkpoint = _copy_with_options(
    tmp_path,
    teacher_run,
    init_std=0.3,
    learning_rate=1e-4,
    lr_schedule="fixed",
    entropy_coef=0.0,
    reference_bc=1.0,
    amp_grad_penalty=50.0,
  )
  resumed = from_checkpoint_runs(TrainOptions(resume=checkpoint))
  settings = (resumed.init_std, resumed.learning_rate, resumed.lr_schedule, resumed.entropy_coef)
  assert settings == (0.3, 1e-4, "fixed", 0.0) and resumed.reference_bc == 1.0
  assert resumed.amp_grad_penalty == 50.0
  # A curriculum's next stage turns the reference BC off by giving 0.
  assert from_checkpoint_runs(TrainOptions(resume=checkpoint, reference_bc=0.0)).reference_bc == 0
  assert (
    from_checkpoint_runs(TrainOptions(resume=checkpoint, learning_rate=5e-5)).learning_rate == 5e-5
  )


@pytest.mark.parametrize(
  "flag", ["--init-std", "--learning-rate", "--amp-batch-size", "--amp-grad-penalty"]
)
@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_learner_options_must_be_positive(flag, value, capsys) -> None:
  if flag == "--amp-batch-size" and value == "nan":
    value = "-4"  # an int option: tyro refuses "nan" itself
  assert main(["train", "teacher", flag, value, "--num-envs", "1", "--max-iterations", "1"]) == 2
  err = capsys.readouterr().err
  assert flag in err and "positive" in err


@pytest.mark.parametrize("flag", ["--entropy-coef", "--reference-bc"])
@pytest.mark.parametrize("value", ["-0.01", "nan", "inf"])
def test_weights_must_be_finite_and_not_negative(flag, value, capsys) -> None:
  argv = ["train", "teacher", flag, value, "--num-envs", "1", "--max-iterations", "1"]
  assert main(argv) == 2
  err = capsys.readouterr().err
  assert flag in err and ">= 0" in err


def test_reference_bc_is_the_teachers() -> None:
  from cwi.scripts.train import agent_cfg

  with pytest.raises(ValueError, match="--reference-bc is the teacher's"):
    agent_cfg(TrainOptions(stage="student", teacher="t.pt", reference_bc=1.0))


def test_resume_keeps_the_runs_size_unless_given(tmp_path, teacher_run) -> None:
  """A `--resume` without `--num-envs` trained 4096 envs on the CPU instead of the run's 256 (16x
  slower per iteration, and not the run it continues)."""

  from cwi.scripts.train import from_checkpoint_runs

  checkpoint = _copy_with_options(tmp_path, teacher_run, num_envs=256, num_steps_per_env=32)
  resumed = from_checkpoint_runs(TrainOptions(resume=checkpoint))
  assert (resumed.num_envs, resumed.num_steps_per_env) == (256, 32)
  given = from_checkpoint_runs(TrainOptions(resume=checkpoint, num_envs=64, num_steps_per_env=16))
  assert (given.num_envs, given.num_steps_per_env) == (64, 16)
