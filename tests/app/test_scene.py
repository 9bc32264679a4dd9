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
    # The issue: every object was drawn black (its texture atlas' mean). Now each object's vertex
    # colours come from its texture: not dark, and not all the same colour.
    objs = {g.body: g for g in s.geoms if g.body.endswith("_main") and g.colors is not None}
    assert {f"{o}_main" for o in libero_sim.objects_of_interest} <= set(objs)
    means = np.array([g.colors.mean(axis=0) for g in objs.values()])
    assert (means.mean(axis=1) > 60).all(), dict(zip(objs, means.round()))
    assert np.ptp(means, axis=0).max() > 40  # the soup can is not the basket's colour
    floor = next(g for g in s.geoms if g.name == "floor")
    assert floor.texture is not None and floor.texture.mean() > 60  # the floor's wood, tiled


def _textured_xml(tmp_path):
    """A pyramid mesh whose UVs (v 0.1–0.3) land in the green top rows of a green/red texture, and a
    floor plane with a tiled texture. (Checked once against MuJoCo's own renderer: it draws this mesh
    green, so v indexes the texture's rows as we sample them.)"""
    from PIL import Image

    img = np.zeros((8, 8, 3), np.uint8)
    img[:4], img[4:] = (0, 255, 0), (255, 0, 0)
    Image.fromarray(img).save(tmp_path / "t.png")
    return f"""<mujoco><asset><texture name="t" type="2d" file="{tmp_path / 't.png'}"/>
      <material name="m" texture="t"/><material name="floor" texture="t" texrepeat="2 3" texuniform="true"/>
      <mesh name="q" vertex="-1 -1 0 1 -1 0 1 1 0 -1 1 0 0 0 -0.5" face="0 1 2 0 2 3 0 4 1 1 4 2 2 4 3 3 4 0"
            texcoord="0 0.1 1 0.1 1 0.3 0 0.3 0.5 0.2"/></asset>
      <worldbody><geom name="floor" type="plane" size="2 1 0.1" material="floor"/>
        <body name="obj"><freejoint/><geom name="q" type="mesh" mesh="q" material="m"/></body></worldbody></mujoco>"""


def test_textured_mesh_takes_its_colours_from_the_texture_at_its_uvs(tmp_path):
    """LIBERO's objects: white material, all the look in a texture atlas. The mean of this texture is
    olive (127, 127, 0); the mesh only shows its green part and must be green, not the mean."""
    from core.sim.scene import extract_scene, load_scene

    m = mujoco.MjModel.from_xml_string(_textured_xml(tmp_path))
    s = extract_scene(m, cache=tmp_path / "cache")
    g = {x.name: x for x in s.geoms}
    assert g["q"].colors is not None and len(g["q"].colors) == len(g["q"].vertices)
    np.testing.assert_array_equal(g["q"].colors, np.tile([0, 255, 0], (len(g["q"].vertices), 1)))
    assert g["q"].rgba == (0.0, 1.0, 0.0, 1.0)
    floor = g["floor"]  # a tiled texture: texrepeat per metre (texuniform) over the 4 m × 2 m plane
    assert floor.texture is not None and floor.texture.shape == (8, 8, 3)
    np.testing.assert_allclose(floor.uv.max(axis=0), [2 * 4, 3 * 2])
    again = load_scene(next((tmp_path / "cache").glob("*.npz")))  # colours and textures survive the cache
    ga = {x.name: x for x in again.geoms}
    np.testing.assert_array_equal(ga["q"].colors, g["q"].colors)
    np.testing.assert_array_equal(ga["floor"].texture, floor.texture)
    assert ga["floor"].uv.shape == (4, 2)


def test_decimated_textured_mesh_keeps_texture_colours(tmp_path):
    """Decimation collapses faces; each new face takes the colour of the nearest original face, so a
    two-coloured texture stays two-coloured (no smear across the UV seam)."""
    from PIL import Image

    from core.sim.scene import extract_scene

    img = np.zeros((4, 8, 3), np.uint8)
    img[:, :4], img[:, 4:] = (255, 0, 0), (0, 0, 255)  # left half red, right half blue
    Image.fromarray(img).save(tmp_path / "rb.png")
    ico = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    uv = np.stack([(ico.vertices[:, 0] > 0) * 0.5 + 0.2, np.full(len(ico.vertices), 0.5)], axis=1)  # x>0 → blue
    xml = f"""<mujoco><asset><texture name="t" type="2d" file="{tmp_path / 'rb.png'}"/><material name="m" texture="t"/>
      <mesh name="b" vertex="{' '.join(f'{x:.5f}' for x in ico.vertices.ravel())}"
            face="{' '.join(str(i) for i in ico.faces.ravel())}" texcoord="{' '.join(f'{x:.3f}' for x in uv.ravel())}"/>
      </asset><worldbody><geom name="b" type="mesh" mesh="b" material="m"/></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    g = extract_scene(m, face_budget=300, cache=False).geoms[0]
    assert len(g.faces) <= 400  # decimated from 5120
    far = np.abs(g.vertices[:, 0]) > 0.05  # away from the seam at x = 0
    red = g.vertices[far, 0] < 0
    assert (g.colors[far][red][:, 0] > 200).all() and (g.colors[far][~red][:, 2] > 200).all()


def test_geom_glb_is_a_lit_double_sided_gltf(tmp_path):
    """What the browser gets: a binary glTF trimesh can read back, with a non-metallic double-sided
    material (glTF's default is metallic, i.e. near black without an environment map)."""
    import io
    import json
    import struct

    from core.sim.gltf import geom_glb
    from core.sim.scene import extract_scene

    m = mujoco.MjModel.from_xml_string(_textured_xml(tmp_path))
    for g in extract_scene(m, cache=False).geoms:
        data = geom_glb(g)
        n = struct.unpack("<I", data[12:16])[0]
        doc = json.loads(data[20:20 + n])
        mat = doc["materials"][0]
        assert mat["doubleSided"] and mat["pbrMetallicRoughness"]["metallicFactor"] == 0.0
        attrs = doc["meshes"][0]["primitives"][0]["attributes"]
        assert ("COLOR_0" in attrs) == (g.colors is not None) and ("TEXCOORD_0" in attrs) == (g.texture is not None)
        back = trimesh.load(io.BytesIO(data), file_type="glb")
        mesh = next(iter(back.geometry.values()))
        assert len(mesh.faces) == len(g.faces)
