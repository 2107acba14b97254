"""Our Oli MJCF against LimX's published URDF/SRDF (../shared/robots/HU_D04_01).

The reference is read independently of the code under test: ElementTree for the figures, and
MuJoCo's own URDF importer for forward kinematics.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from cwi.robots import get_robot

REF = ("robots", "HU_D04_01")


@pytest.fixture(scope="module")
def urdf_root():
  from tests.conftest import shared_path

  return ET.parse(shared_path(*REF, "HU_D04_01.urdf")).getroot()


@pytest.fixture(scope="module")
def oli_model():
  return get_robot("oli").compile_raw_model()


@pytest.fixture(scope="module")
def urdf_model():
  """The URDF loaded by MuJoCo's importer: meshes dropped, fixed frames kept as bodies."""
  from tests.conftest import shared_path

  text = shared_path(*REF, "HU_D04_01.urdf").read_text()
  text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
  text = re.sub(r"<collision>.*?</collision>", "", text, flags=re.S)
  text = text.replace(
    '<robot\n  name="HU_D04_01">',
    '<robot name="HU_D04_01"><mujoco><compiler fusestatic="false" discardvisual="true"/></mujoco>',
  )
  assert "fusestatic" in text, "URDF header changed; update the test's loader"
  return mujoco.MjModel.from_xml_string(text)


def _revolute(urdf_root):
  return {j.get("name"): j for j in urdf_root.findall("joint") if j.get("type") == "revolute"}


def test_every_joint_matches_the_urdf_limits_and_axis(urdf_root, oli_model):
  joints = _revolute(urdf_root)
  assert len(joints) == 31
  for name, joint in joints.items():
    limit = joint.find("limit")
    jid = oli_model.joint(name).id
    assert tuple(oli_model.jnt_range[jid]) == pytest.approx(
      (float(limit.get("lower")), float(limit.get("upper"))), abs=1e-9
    ), name
    axis = np.array([float(x) for x in joint.find("axis").get("xyz").split()])
    np.testing.assert_allclose(oli_model.jnt_axis[jid], axis / np.linalg.norm(axis), atol=1e-6)


def test_effort_and_velocity_limits_follow_the_urdf(urdf_root):
  spec = get_robot("oli")
  for name, joint in _revolute(urdf_root).items():
    limit = joint.find("limit")
    effort = float(limit.get("effort"))
    linkage = re.fullmatch(r".*_ankle_(pitch|roll)_joint|waist_(roll|pitch)_joint", name)
    assert spec.joint(name).effort_limit == pytest.approx(2 * effort if linkage else effort), name
    assert spec.joint(name).velocity_limit == pytest.approx(float(limit.get("velocity"))), name


def test_armature_is_rotor_inertia_times_gear_squared():
  from tests.conftest import shared_path

  srdf = ET.parse(shared_path(*REF, "HU_D04_01.srdf")).getroot()
  model = get_robot("oli").compile_raw_model()
  rotors = list(srdf.iter("joint"))
  assert len(rotors) == 31
  for rotor in rotors:
    expected = float(rotor.get("mass")) * float(rotor.get("gear_ratio")) ** 2
    jid = model.joint(rotor.get("name")).id
    assert model.dof_armature[model.jnt_dofadr[jid]] == pytest.approx(expected, rel=1e-4)


def test_link_masses_inertias_and_total_mass(urdf_root, oli_model, urdf_model):
  total = 0.0
  for link in urdf_root.findall("link"):
    mass = float(link.find("inertial/mass").get("value"))
    total += mass
    bid = mujoco.mj_name2id(oli_model, mujoco.mjtObj.mjOBJ_BODY, link.get("name"))
    if bid < 0:
      # Only massless marker frames (1 g) are modelled as sites instead of bodies.
      assert mass <= 1e-3, link.get("name")
      continue
    assert oli_model.body_mass[bid] == pytest.approx(mass, rel=0.01), link.get("name")
    ref = urdf_model.body(link.get("name")).id
    np.testing.assert_allclose(
      np.sort(oli_model.body_inertia[bid]),
      np.sort(urdf_model.body_inertia[ref]),
      rtol=0.01,
      atol=1e-9,
    )
    np.testing.assert_allclose(oli_model.body_ipos[bid], urdf_model.body_ipos[ref], atol=1e-6)
  assert oli_model.body_subtreemass[1] == pytest.approx(total, rel=0.01)
  assert total == pytest.approx(52.93, abs=0.01)


def test_key_body_positions_match_urdf_kinematics(oli_model, urdf_model):
  spec = get_robot("oli")
  bodies = {
    spec.base_body,
    *spec.foot_bodies,
    *spec.upper_key_bodies.values(),
    *spec.lower_key_bodies.values(),
    spec.head_body,
  }
  ours, ref = mujoco.MjData(oli_model), mujoco.MjData(urdf_model)
  rng = np.random.default_rng(0)
  worst = 0.0
  for _ in range(100):
    ours.qpos[:] = oli_model.qpos0
    ours.qpos[:3] = 0.0
    ours.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    for name in spec.joint_names:
      lo, hi = oli_model.joint(name).range
      value = rng.uniform(lo, hi)
      ours.qpos[oli_model.joint(name).qposadr[0]] = value
      ref.qpos[urdf_model.joint(name).qposadr[0]] = value
    mujoco.mj_kinematics(oli_model, ours)
    mujoco.mj_kinematics(urdf_model, ref)
    base_ref = ref.body("base_link").xpos.copy()  # the importer may place the root elsewhere
    for body in bodies:
      error = np.linalg.norm(ours.body(body).xpos - (ref.body(body).xpos - base_ref))
      worst = max(worst, float(error))
      # Orientation of the frame too (hand frame and all): angle between rotations.
      r = ours.body(body).xmat.reshape(3, 3).T @ ref.body(body).xmat.reshape(3, 3)
      assert np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)) < 1e-4, body
  assert worst < 2e-3, f"worst key-body position error {worst * 1000:.3f} mm"
