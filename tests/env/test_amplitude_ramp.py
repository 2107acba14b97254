"""The arm-motion ramp (`cwi.env.amplitude_ramp`): its rule by hand-computed cases; on an exact Oli
teacher env (2 envs, CPU), the scaled references against M_u and the robot's own kinematics, the
data starts at the scaled arms, the curriculum term's counting and its state; `cwi train
--upper-amplitude`'s checks and its checkpointed amplitude restored by `--resume`."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from cwi.env import amplitude_ramp as ramp
from cwi.env.commands import UPPER_COMMAND
from cwi.robots import get_robot
from tests.helpers import small_run

SPEC = get_robot("oli")


def test_the_amplitude_rises_on_long_episodes_falls_on_short_ones_and_stays_in_range() -> None:
  rule = dict(up_s=5.0, down_s=3.0, step=0.05)
  assert ramp.next_amplitude(0.3, 5.0, **rule) == pytest.approx(0.35)
  assert ramp.next_amplitude(0.3, 4.99, **rule) == 0.3
  assert ramp.next_amplitude(0.3, 3.0, **rule) == 0.3
  assert ramp.next_amplitude(0.3, 2.99, **rule) == pytest.approx(0.25)
  assert ramp.next_amplitude(0.98, 9.0, **rule) == 1.0
  assert ramp.next_amplitude(0.02, 1.0, **rule) == 0.0


@pytest.fixture(scope="module")
def ramp_env(oli_dataset):
  from cwi.env.grouped import CwiRlEnv
  from tests.env.conftest import exact_env_cfg

  cfg = exact_env_cfg("oli", "teacher", oli_dataset, 2)
  ramp.use_amplitude_ramp(cfg, 0.5)
  env = CwiRlEnv(cfg, device="cpu")
  env.reset()
  yield env
  env.close()


def _term(env) -> ramp.AmplitudeRampCommand:
  term = env.command_manager.get_term(UPPER_COMMAND)
  assert isinstance(term, ramp.AmplitudeRampCommand)
  return term


def test_the_references_are_m_u_scaled_about_q0_with_their_own_kinematics(ramp_env) -> None:
  term = _term(ramp_env)
  m_u = term.reference.frames(term.frame)
  q0 = term.fk.upper_q0
  torch.testing.assert_close(term.ref["joint_pos"], q0 + 0.5 * (m_u["joint_pos"] - q0))
  torch.testing.assert_close(term.ref["joint_vel"], 0.5 * m_u["joint_vel"])
  # The robot's FK at the scaled joints is the rest of the reference: checked in MuJoCo.
  robot = ramp_env.scene["robot"]
  ids = torch.tensor([robot.joint_names.index(j) for j in SPEC.upper_joints])
  from mjlab.managers.scene_entity_config import SceneEntityCfg

  from cwi.env import mdp

  robot.write_joint_state_to_sim(term.ref["joint_pos"], torch.zeros(2, len(ids)), joint_ids=ids)
  ramp_env.sim.forward()
  hands = SceneEntityCfg("robot", site_names=tuple(f.site for f in SPEC.hand_frames))
  hands.resolve(ramp_env.scene)
  assert (mdp.hand_position_error(ramp_env, hands) < 1e-4).all()
  # At amplitude 1 the FK of M_u's own joints reproduces the library's link poses and hands (the
  # FK the dataset builder wrote them with; float16 storage), and the frames are the library's.
  full = term.fk.fields(m_u["joint_pos"], m_u["joint_vel"])
  for name in ("body_pos", "hand_keypoints"):
    assert (full[name] - m_u[name]).abs().max() < 5e-3, name
  term.set_amplitude(1.0)
  try:
    torch.testing.assert_close(term.ref["hand_keypoints"], m_u["hand_keypoints"])
    term.set_amplitude(0.0)
    torch.testing.assert_close(term.ref["joint_pos"], q0.expand(2, -1))
  finally:
    term.set_amplitude(0.5)


def test_data_starts_put_the_arms_at_the_scaled_reference(ramp_env) -> None:
  term = _term(ramp_env)
  ramp_env.reset()
  robot = ramp_env.scene["robot"]
  ids = [robot.joint_names.index(j) for j in SPEC.upper_joints]
  soft = robot.data.soft_joint_pos_limits[:, ids]
  expected = torch.clamp(term.ref["joint_pos"], soft[..., 0], soft[..., 1])  # as the writer does
  torch.testing.assert_close(robot.data.joint_pos[:, ids], expected, atol=1e-5, rtol=0)


def _assert_counted_after_one_episode_length(env, term, start: int) -> None:
  """Two 50-step episodes end at env steps `start`, `start + L - 1` and `start + L` (L the max
  episode length): only those at `start + L` count."""
  env.episode_length_buf[:] = 50
  length = env.max_episode_length
  for offset, counted in ((0, 0), (length - 1, 0), (length, 2)):
    env.common_step_counter = start + offset
    ramp.upper_amplitude_curriculum(env, torch.tensor([0, 1]))
    assert term.ended_episodes == counted, offset


def test_episodes_count_only_once_any_length_could_have_ended(ramp_env) -> None:
  # Right after a start or resume only the short episodes have ended yet: counting them would
  # pull the amplitude down. Nothing counts for one full episode length after the first reset.
  term = _term(ramp_env)
  saved = term.state_dict()
  counter = ramp_env.common_step_counter
  try:
    term.started_at = None
    term.episode_counted[:] = True
    term.ended_episodes = term.ended_steps = 0
    term.last_check = counter + ramp_env.max_episode_length  # no interval due: counts stay
    _assert_counted_after_one_episode_length(ramp_env, term, counter)
  finally:
    ramp_env.common_step_counter = counter
    term.load_state_dict(saved)


def test_a_resume_waits_one_episode_length_too(ramp_env) -> None:
  # A resume builds the env (whose first reset calls the curriculum), then `CwiRunner.load`
  # restores the env's step counter and the term's state: the counter jumps by the steps of
  # the run so far, and the wait must start from the restored counter, not from the first call.
  term = _term(ramp_env)
  saved = term.state_dict()
  counter = ramp_env.common_step_counter
  length = ramp_env.max_episode_length
  try:
    term.started_at = counter  # the curriculum's first call, at the env's first reset
    term.episode_counted[:] = True
    resumed = counter + 100 * length
    term.load_state_dict(
      saved | {"last_check": resumed + length, "ended_episodes": 0, "ended_steps": 0}
    )
    _assert_counted_after_one_episode_length(ramp_env, term, resumed)
  finally:
    ramp_env.common_step_counter = counter
    term.load_state_dict(saved)


def test_an_env_s_first_episode_is_not_counted(ramp_env) -> None:
  # rsl_rl starts training with random episode lengths (init_at_random_ep_len): the first
  # episode each env ends after the command was built has a length it did not live.
  term = _term(ramp_env)
  saved = term.state_dict()
  counter = ramp_env.common_step_counter
  try:
    term.last_check, term.ended_episodes, term.ended_steps = counter, 0, 0
    term.started_at = counter - ramp_env.max_episode_length
    term.episode_counted[:] = False  # as built
    ramp_env.episode_length_buf[:] = 0  # a reset of envs that ended no episode
    ramp.upper_amplitude_curriculum(ramp_env, torch.tensor([0, 1]))
    ramp_env.episode_length_buf[:] = 900
    ramp.upper_amplitude_curriculum(ramp_env, torch.tensor([0, 1]))
    assert (term.ended_episodes, term.ended_steps) == (0, 0)
    ramp_env.episode_length_buf[:] = 100
    ramp.upper_amplitude_curriculum(ramp_env, torch.tensor([1]))
    assert (term.ended_episodes, term.ended_steps) == (1, 100)
  finally:
    term.load_state_dict(saved)


def test_an_env_whose_first_episode_ended_in_the_wait_counts_from_its_next(ramp_env) -> None:
  # Every env ends its random-length first episode within one episode length, i.e. within the
  # wait. Their next episodes must all count once the wait is over: were the first ones only
  # noticed after it, the envs that live long would be missing from the next intervals, whose
  # mean would then be of the short episodes alone (piece 11: 1.7 s counted where the episodes
  # that ended lasted 6.2 s, and the amplitude fell 0.60 -> 0.50 after a resume).
  term = _term(ramp_env)
  saved = term.state_dict()
  counter = ramp_env.common_step_counter
  length = ramp_env.max_episode_length
  try:
    term.started_at = None
    term.episode_counted[:] = False  # as built
    term.ended_episodes = term.ended_steps = 0
    term.last_check = counter + 2 * length  # no interval due: counts stay
    ramp_env.episode_length_buf[:] = 0  # the env's own first reset
    ramp.upper_amplitude_curriculum(ramp_env, torch.tensor([0, 1]))
    ramp_env.common_step_counter = counter + length // 2
    ramp_env.episode_length_buf[:] = 300  # the first episodes end, in the wait
    ramp.upper_amplitude_curriculum(ramp_env, torch.tensor([0, 1]))
    assert (term.ended_episodes, term.ended_steps) == (0, 0)
    ramp_env.common_step_counter = counter + length + 1
    ramp_env.episode_length_buf[:] = 600  # the next ones, after it
    ramp.upper_amplitude_curriculum(ramp_env, torch.tensor([0, 1]))
    assert (term.ended_episodes, term.ended_steps) == (2, 1200)
  finally:
    ramp_env.common_step_counter = counter
    term.load_state_dict(saved)


def test_the_term_moves_the_amplitude_once_per_interval_on_the_episodes_that_ended(
  ramp_env,
) -> None:
  term = _term(ramp_env)
  saved = term.state_dict()
  counter = ramp_env.common_step_counter
  term.episode_counted[:] = True  # past each env's first episode
  term.started_at = counter - ramp_env.max_episode_length  # and past the first episode length
  interval = round(ramp.INTERVAL_S / ramp_env.step_dt)  # 250 env steps
  long_episode = round(6.0 / ramp_env.step_dt)
  short_episode = round(1.0 / ramp_env.step_dt)
  both = torch.tensor([0, 1])
  try:
    term.last_check = counter
    term.ended_episodes = term.ended_steps = 0
    for offset, length, expected in (
      (10, 0, 0.5),  # nothing ended
      (20, long_episode, 0.5),  # counted, not due yet
      (interval, long_episode, 0.55),  # due: 6 s on average
      (interval + 5, short_episode, 0.55),  # counted for the next interval
      (2 * interval, short_episode, 0.50),  # due: 1 s on average
    ):
      ramp_env.common_step_counter = counter + offset
      ramp_env.episode_length_buf[:] = length
      logged = ramp.upper_amplitude_curriculum(ramp_env, both)
      assert logged["amplitude"] == pytest.approx(expected)
      assert term.amplitude == pytest.approx(expected)
    q0 = term.fk.upper_q0
    m_u = term.reference.frames(term.frame)["joint_pos"]
    torch.testing.assert_close(term.ref["joint_pos"], q0 + 0.5 * (m_u - q0))
  finally:
    ramp_env.common_step_counter = counter
    term.load_state_dict(saved)
  assert term.state_dict() == saved


def test_bad_amplitudes_and_sources_are_named(oli_dataset, tmp_path) -> None:
  from cwi.scripts.train import run_training
  from tests.env.conftest import exact_env_cfg

  cfg = exact_env_cfg("oli", "teacher", oli_dataset, 2)
  with pytest.raises(
    ValueError, match=r"--upper-amplitude: 1.5, expected an amplitude in \[0, 1\]"
  ):
    ramp.use_amplitude_ramp(cfg, 1.5)
  cfg.commands[UPPER_COMMAND].source = "nominal"
  with pytest.raises(ValueError, match=r"scales CWI's M_u reference.*source 'nominal'"):
    ramp.use_amplitude_ramp(cfg, 0.2)
  options = small_run(tmp_path, oli_dataset, upper_amplitude=0.2, upper_reference="nominal")
  with pytest.raises(ValueError, match="--upper-amplitude scales M_u's references"):
    run_training(options, log=lambda _: None)


def test_a_ramp_run_saves_its_amplitude_and_resume_goes_on_from_it(oli_dataset, tmp_path) -> None:
  from cwi.learning.runner import ENV_TERM_STATE
  from cwi.scripts.train import run_training

  options = small_run(tmp_path / "logs", oli_dataset, upper_amplitude=0.2)
  result = run_training(options, log=lambda _: None)
  saved = torch.load(result.checkpoint, weights_only=False)
  assert saved["infos"][ENV_TERM_STATE][UPPER_COMMAND]["amplitude"] == pytest.approx(0.2)
  saved["infos"][ENV_TERM_STATE][UPPER_COMMAND]["amplitude"] = 0.65
  resume_from = tmp_path / "ramped.pt"
  torch.save(saved, resume_from)
  resumed = run_training(dataclasses.replace(options, resume=str(resume_from)), log=lambda _: None)
  state = torch.load(resumed.checkpoint, weights_only=False)["infos"][ENV_TERM_STATE]
  assert state[UPPER_COMMAND]["amplitude"] == pytest.approx(0.65)
  # Without the flag the run trains on M_u as it is: no ramp, no saved amplitude.
  plain = run_training(
    dataclasses.replace(options, resume=str(resume_from), upper_amplitude=None),
    log=lambda _: None,
  )
  state = torch.load(plain.checkpoint, weights_only=False)["infos"][ENV_TERM_STATE]
  assert UPPER_COMMAND not in state
