"""core.sim.scene: MuJoCo model → decimated meshes per body, on a small MJCF and on a real LIBERO scene."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
trimesh = pytest.importorskip("trimesh")


def _xml() -> str:
    ico = trimesh.creation.icosphere(subdivisions=4, radius=0.1)  # 5120 faces: decimation has work to do
    verts = " ".join(f"{x:.5f}" for x in ico.vertices.ravel())
    faces = " ".join(str(i) for i in ico.faces.ravel())
    return f"""<mujoco><asset><mesh name="ball" vertex="{verts}" face="{faces}"/>
      <material name="red" rgba="1 0 0 1"/></asset>
      <worldbody><geom name="floor" type="plane" size="1 1 0.1" rgba="0.8 0.8 0.8 1"/>
        <body name="arm" pos="0 0 0.5"><joint type="hinge" axis="0 1 0"/>
          <geom name="box" type="box" size="0.1 0.2 0.3" pos="0.1 0 0" material="red"/>
          <geom name="cap" type="capsule" size="0.05 0.2" rgba="0 1 0 1"/>
          <body name="hand" pos="0 0 0.4"><joint type="hinge" axis="1 0 0"/>
            <geom name="cyl" type="cylinder" size="0.05 0.1"/><geom name="ball" type="mesh" mesh="ball"/>
            <geom name="sph" type="sphere" size="0.05" rgba="0 0 1 0"/></body></body></worldbody></mujoco>"""


@pytest.fixture(scope="module")
def small():
    m = mujoco.MjModel.from_xml_string(_xml())
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def test_small_model_geoms_bodies_colours(small, tmp_path):
    from core.sim.scene import extract_scene

    m, _ = small
    s = extract_scene(m, face_budget=100_000, cache=tmp_path)
    names = {g.name: g for g in s.geoms}
    assert set(names) == {"floor", "box", "cap", "cyl", "ball"}  # the alpha-0 sphere is not drawn
    assert s.bodies == ["world", "arm", "hand"]
    assert names["box"].rgba == (1.0, 0.0, 0.0, 1.0)  # from the material: the geom keeps the default grey
    assert names["ball"].body == "hand" and len(names["ball"].faces) == 5120
    np.testing.assert_allclose(names["box"].pos, [0.1, 0, 0])
    box = names["box"].vertices
    np.testing.assert_allclose(box.max(0) - box.min(0), [0.2, 0.4, 0.6], atol=1e-6)


def test_decimation_meets_budget_and_cache_round_trips(small, tmp_path):
    from core.sim.scene import extract_scene

    m, _ = small
    s = extract_scene(m, face_budget=1000, cache=tmp_path)
    assert s.source_faces > 5000 and s.n_faces <= 1200
    assert len(list(tmp_path.glob("*.npz"))) == 1
    again = extract_scene(m, face_budget=1000, cache=tmp_path)  # from disk
    assert [g.name for g in again.geoms] == [g.name for g in s.geoms]
    for a, b in zip(again.geoms, s.geoms):
        np.testing.assert_array_equal(a.faces, b.faces)
        assert a.rgba == b.rgba


def test_body_poses_follow_the_joints(small):
    from core.sim.scene import body_poses, extract_scene

    m, d = small
    s = extract_scene(m, cache=False)
    pos0, q0 = body_poses(d, s)
    d.qpos[:] = [0.5, 0.3]
    mujoco.mj_forward(m, d)
    pos1, q1 = body_poses(d, s)
    assert pos0.shape == (3, 3) and q0.shape == (3, 4)
    assert not np.allclose(q0[1], q1[1]) and not np.allclose(pos0[2], pos1[2])
    np.testing.assert_allclose(pos0[0], pos1[0])  # the world does not move


def test_real_libero_scene_decimates_to_budget(libero_sim, tmp_path):
    from core.sim.scene import extract_scene

    s = extract_scene(libero_sim.mj_model, face_budget=20_000, cache=tmp_path)
    assert s.source_faces > 200_000  # LIBERO's full-resolution visual meshes
    assert s.n_faces <= 25_000
    for body in ("robot0_link0", "gripper0_right_gripper", *[f"{o}_main" for o in libero_sim.objects_of_interest]):
        assert body in s.bodies
    assert all(len(g.faces) > 0 and np.isfinite(g.vertices).all() for g in s.geoms)
