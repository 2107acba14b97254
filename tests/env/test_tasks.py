"""The registered CWI tasks: mjlab finds them through its entry point, each variant's cfg holds
the groups its policy and the algorithms need (the student none of the privileged ones), a bad
dataset path is refused by name, and every task runs 50 steps of random actions as registered
(domain randomisation on) on the CPU."""

from __future__ import annotations

from importlib.metadata import entry_points

import pytest
import torch
from mjlab.tasks.registry import list_tasks, load_env_cfg, load_rl_cfg

from cwi.env.data import resolve_dataset
from cwi.env.grouped import CwiRlEnv
from cwi.tasks.env_cfg import make_env_cfg
from cwi.tasks.ids import cwi_task_ids, parse_task_id

TASKS = [
  "Cwi-Teacher-Oli",
  "Cwi-Student-Oli",
  "Cwi-Student-Oli-Joint",
  "Cwi-Teacher-G1",
  "Cwi-Student-G1",
  "Cwi-Student-G1-Joint",
]
PRIVILEGED_TERMS = {
  "base_lin_vel",
  "foot_contact",
  "base_height",
  "foot_friction",
  "base_mass_ratio",
  "base_com_offset",
  "upper_reference",
}


def test_mjlab_finds_the_tasks_through_its_entry_point() -> None:
  points = {e.name: e.value for e in entry_points(group="mjlab.tasks")}
  assert points.get("cwi") == "cwi.mjlab_tasks", "reinstall: pip install -e ."
  import mjlab  # noqa: F401  (imports the entry points)

  assert sorted(cwi_task_ids()) == sorted(TASKS)
  assert set(TASKS) <= set(list_tasks())


@pytest.mark.parametrize("task", TASKS)
def test_task_cfg_groups(task: str) -> None:
  robot, variant = parse_task_id(task)
  cfg = load_env_cfg(task)
  groups = set(cfg.observations)
  assert {"teacher", "critic", "amp", "amp_cond"} <= groups
  actor = load_rl_cfg(task).obs_groups["actor"]
  assert actor == (variant,)
  assert load_rl_cfg(task).obs_groups["critic"] == ("critic",)
  if variant == "teacher":
    assert groups == {"teacher", "critic", "amp", "amp_cond"}
  else:
    assert groups == {variant, "teacher", "critic", "amp", "amp_cond"}
    student = set(cfg.observations[variant].terms)
    assert not student & PRIVILEGED_TERMS
    assert ("upper_joint_reference" in student) == (variant == "student_joint")
  assert "time_out" in cfg.terminations
  # The viewer's variant: no time-out, no randomisation events.
  play = load_env_cfg(task, play=True)
  assert "time_out" not in play.terminations
  assert set(play.events) <= {"reset_scene_to_default"}
  assert cfg.commands["upper"].dataset == ""
  assert ("head" in cfg.commands) == (robot == "oli")


def test_unknown_task_and_variant_are_named() -> None:
  with pytest.raises(ValueError, match="Cwi-Teacher-Oli"):
    parse_task_id("Cwi-Teacher-Olli")
  with pytest.raises(ValueError, match="'pupil'"):
    make_env_cfg("oli", "pupil")  # type: ignore[arg-type]


def test_bad_dataset_paths_are_refused_by_name(tmp_path, oli_dataset) -> None:
  with pytest.raises(FileNotFoundError, match=str(tmp_path)):
    resolve_dataset(tmp_path, "oli")
  with pytest.raises(ValueError, match="'oli', but the task is for 'g1'"):
    resolve_dataset(oli_dataset, "g1")
  assert resolve_dataset(oli_dataset, "oli") == oli_dataset


@pytest.mark.parametrize("task", TASKS)
def test_random_rollout_as_registered(task: str, request: pytest.FixtureRequest) -> None:
  robot, variant = parse_task_id(task)
  cfg = load_env_cfg(task)
  cfg.scene.num_envs = 2
  cfg.commands["upper"].dataset = str(request.getfixturevalue(f"{robot}_dataset"))
  env = CwiRlEnv(cfg, device="cpu")
  try:
    torch.manual_seed(0)
    obs, _ = env.reset()
    dims = env.action_manager.total_action_dim
    for _ in range(50):
      obs, reward, _, _, extras = env.step(torch.rand(2, dims) * 2.0 - 1.0)
      for group, value in obs.items():
        assert torch.isfinite(value).all(), (task, group)
      assert torch.isfinite(reward).all()
      assert torch.allclose(extras["reward_groups"].sum(-1), reward, atol=1e-5)
    assert obs[variant].shape[0] == 2
  finally:
    env.close()
