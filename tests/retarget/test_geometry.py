"""The lowest point of collision geometry, checked against dense samples of each geom's surface
and against MuJoCo's own distance to a ground plane."""

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cwi.retarget.robot_points import FootGeometry, collision_geoms, geom_lowest_point

# One free body carrying every supported type; the mesh is an irregular convex polyhedron. The
# large margin makes MuJoCo report every geom's distance to the floor (set after compiling, it
# would not reach the broad phase).
_MESH_VERTICES = np.array(
  [
    [0.05, 0.0, 0.0],
    [-0.03, 0.04, 0.01],
    [-0.02, -0.05, 0.0],
    [0.0, 0.01, 0.06],
    [0.01, -0.01, -0.04],
    [0.03, 0.03, -0.02],
  ]
)
_XML = f"""
<mujoco>
  <default><geom margin="2"/></default>
  <asset>
    <mesh name="rock" vertex="{" ".join(map(str, _MESH_VERTICES.ravel()))}"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="foot" pos="0 0 1">
      <freejoint/>
      <geom name="sphere" type="sphere" size="0.03" pos="0.1 0 0"/>
      <geom name="capsule" type="capsule" size="0.01 0.08" pos="0 0.1 0" euler="0 90 10"/>
      <geom name="cylinder" type="cylinder" size="0.02 0.04" pos="0 -0.1 0" euler="30 0 0"/>
      <geom name="box" type="box" size="0.1 0.04 0.01" pos="-0.1 0 0.02" euler="5 10 0"/>
      <geom name="ellipsoid" type="ellipsoid" size="0.05 0.02 0.03" pos="0 0 0.1" euler="20 0 40"/>
      <geom name="mesh" type="mesh" mesh="rock" pos="0.05 0.05 -0.05"/>
      <geom name="visual" type="box" size="1 1 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
  return mujoco.MjModel.from_xml_string(_XML)


def _sphere(n: int) -> np.ndarray:
  """n near-uniform unit vectors (Fibonacci lattice)."""
  i = np.arange(n) + 0.5
  z = 1.0 - 2.0 * i / n
  phi = np.pi * (1.0 + 5**0.5) * i
  r = np.sqrt(1.0 - z**2)
  return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _surface_samples(model: mujoco.MjModel, g: int, n: int = 40_000) -> np.ndarray:
  """Points on the surface of geom g in its own frame, by direct parametrisation of the shape."""
  kind, size = model.geom_type[g], model.geom_size[g]
  geom = mujoco.mjtGeom
  if kind == geom.mjGEOM_SPHERE:
    return size[0] * _sphere(n)
  if kind == geom.mjGEOM_ELLIPSOID:
    return size * _sphere(n)
  if kind in (geom.mjGEOM_CAPSULE, geom.mjGEOM_CYLINDER):
    r, h = size[0], size[1]
    theta, z = np.meshgrid(np.linspace(0, 2 * np.pi, 400), np.linspace(-h, h, 100))
    side = np.stack([r * np.cos(theta), r * np.sin(theta), z], axis=-1).reshape(-1, 3)
    if kind == geom.mjGEOM_CAPSULE:
      caps = r * _sphere(n)
      caps[:, 2] += np.where(caps[:, 2] > 0, h, -h)
      return np.concatenate([side, caps])
    rho, theta = np.meshgrid(np.linspace(0, r, 60), np.linspace(0, 2 * np.pi, 400))
    disc = np.stack([rho * np.cos(theta), rho * np.sin(theta)], axis=-1).reshape(-1, 2)
    ends = [np.column_stack([disc, np.full(len(disc), zz)]) for zz in (-h, h)]
    return np.concatenate([side, *ends])
  if kind == geom.mjGEOM_BOX:
    grid = np.stack(np.meshgrid(*[np.linspace(-1, 1, 60)] * 2), axis=-1).reshape(-1, 2)
    faces = []
    for axis in range(3):
      for sign in (-1.0, 1.0):
        f = np.insert(grid, axis, sign, axis=1)
        faces.append(f * size)
    return np.concatenate(faces)
  if kind == geom.mjGEOM_MESH:
    mesh = model.geom_dataid[g]
    vert = model.mesh_vert[
      model.mesh_vertadr[mesh] : model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]
    ]
    face = model.mesh_face[
      model.mesh_faceadr[mesh] : model.mesh_faceadr[mesh] + model.mesh_facenum[mesh]
    ]
    a, b = np.meshgrid(np.linspace(0, 1, 60), np.linspace(0, 1, 60))
    keep = a + b <= 1.0
    bary = np.stack([1 - a[keep] - b[keep], a[keep], b[keep]], axis=1)
    return np.concatenate([bary @ vert[f] for f in face])
  raise AssertionError(kind)


def _random_poses(model, count: int, seed: int = 0):
  """Data for `count` random orientations of the body, plus a few axis-aligned ones (ties)."""
  rng = np.random.default_rng(seed)
  quats = [np.array([1.0, 0, 0, 0]), np.array([0.5**0.5, 0.5**0.5, 0, 0])]
  quats += [Rotation.random(random_state=rng).as_quat(scalar_first=True) for _ in range(count)]
  for quat in quats:
    data = mujoco.MjData(model)
    data.qpos[:3] = (0.0, 0.0, 0.3)
    data.qpos[3:7] = quat
    mujoco.mj_kinematics(model, data)
    yield data


def test_every_geom_type_matches_its_sampled_surface(model) -> None:
  geoms = collision_geoms(model, model.body("foot").id)
  assert [model.geom(g).name for g in geoms] == [
    "sphere",
    "capsule",
    "cylinder",
    "box",
    "ellipsoid",
    "mesh",
  ]
  for data in _random_poses(model, 12):
    for g in geoms:
      pos, rot = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
      vertices = None
      if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        adr, num = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        vertices = model.mesh_vert[adr : adr + num]
      low = geom_lowest_point(model.geom_type[g], model.geom_size[g], pos, rot, vertices)
      world = pos + _surface_samples(model, g) @ rot.T
      name = model.geom(g).name
      # No surface point is below the answer, the answer is (nearly) a surface point, and the
      # samples get as low as it (sampling resolution: about 1 mm on these sizes).
      assert world[:, 2].min() >= low[2] - 1e-9, name
      assert np.linalg.norm(world - low, axis=1).min() < 1.5e-3, name
      assert world[:, 2].min() - low[2] < 2e-4, name


def test_foot_geometry_agrees_with_mujoco_plane_distance(model) -> None:
  """MuJoCo's collision of each geom with the floor plane gives the same height."""
  foot = model.body("foot").id
  geometry = FootGeometry(model, foot, "test model")
  for data in _random_poses(model, 6, seed=1):
    mujoco.mj_collision(model, data)
    dist = [data.contact[i].dist for i in range(data.ncon)]
    low = geometry.lowest_point(data.xpos[foot], data.xmat[foot].reshape(3, 3))
    assert low[2] == pytest.approx(min(dist), abs=2e-6)


def test_foot_geometry_is_batched(model) -> None:
  foot = model.body("foot").id
  geometry = FootGeometry(model, foot, "test model")
  poses = list(_random_poses(model, 5, seed=2))
  body_pos = np.stack([d.xpos[foot] for d in poses])
  body_rot = np.stack([d.xmat[foot].reshape(3, 3) for d in poses])
  batched = geometry.lowest_point(body_pos[None], body_rot[None])[0]
  for i in range(len(poses)):
    np.testing.assert_allclose(batched[i], geometry.lowest_point(body_pos[i], body_rot[i]))


def test_unsupported_geom_type_names_it(model) -> None:
  # A height field cannot be a foot; the compiled model is edited (MJCF refuses it on a body).
  model = mujoco.MjModel.from_xml_string(_XML)
  model.geom_type[model.geom("box").id] = mujoco.mjtGeom.mjGEOM_HFIELD
  with pytest.raises(
    ValueError, match=r"robot x: geom 'box' of body 'foot' has type mjGEOM_HFIELD"
  ):
    FootGeometry(model, model.body("foot").id, "robot x")
  with pytest.raises(ValueError, match="not supported; supported: sphere, capsule"):
    geom_lowest_point(mujoco.mjtGeom.mjGEOM_PLANE, np.ones(3), np.zeros(3), np.eye(3))
