"""A MuJoCo model as decimated triangle meshes per body, for web viewers (pure core, no viser).

Every visual geom becomes one mesh in its body's frame at the geom's local pose: mesh geoms from
`mesh_vert`/`mesh_face`, primitives via trimesh. robosuite/LIBERO put visual geoms in group 1 (group 0
holds the collision hulls); models without group-1 geoms (plain MJCF) show groups 0–2.

Why decimate: LIBERO's scene is ~400k triangles and a software-WebGL browser (SwiftShader) needs
50–80 s per frame at full size. We shrink meshes to a total face budget (proportionally, with a floor
per geom so small parts keep their shape) and cache the result on disk by model hash, since
fast-simplification on the full scene costs seconds and LIBERO rebuilds its model on every reset.

Colour: geom rgba, or the material's rgba when the geom keeps MuJoCo's default grey. Textures matter:
LIBERO's objects are plain white meshes whose look (soup can vs ketchup) is all texture, and their
texture atlases are mostly black padding, so a texture's mean colour is near black. A textured mesh
therefore gets per-vertex colours sampled from its texture at the mesh's own UVs (each decimated face
takes the colour of the nearest original face, so decimation cannot smear UV seams); a textured plane
(the floor) keeps its tiled texture image, downsampled; other textured primitives (walls, cube-mapped
tables) take the texture's mean colour. core.sim.gltf writes such a geom as glTF for the browser.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CACHE_VERSION = 4  # bump when the extraction changes
DEFAULT_FACE_BUDGET = 50_000
MIN_FACES = 24  # per decimated geom: below this, shapes collapse
_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)
MAX_TEXTURE_PX = 256  # a tiled floor image sent to the browser: enough for its pattern


@dataclass
class GeomMesh:
    name: str
    body: str  # owning body's name ("world" for static geoms)
    vertices: np.ndarray  # (V, 3) float32 in the geom frame
    faces: np.ndarray  # (F, 3) uint32
    rgba: tuple[float, float, float, float]
    pos: np.ndarray  # (3,) geom position in its body frame
    wxyz: np.ndarray  # (4,) geom orientation in its body frame
    colors: np.ndarray | None = None  # (V, 3) uint8 per-vertex colours sampled from the texture
    uv: np.ndarray | None = None  # (V, 2) texture coordinates (textured planes), with `texture`
    texture: np.ndarray | None = None  # (H, W, 3) uint8 image, repeated over the uv range


@dataclass
class SceneMeshes:
    geoms: list[GeomMesh]
    bodies: list[str]  # names of the bodies that own at least one geom, in body-id order
    body_ids: np.ndarray  # MuJoCo ids of `bodies`
    source_faces: int  # faces before decimation

    @property
    def n_faces(self) -> int:
        return int(sum(len(g.faces) for g in self.geoms))


def _body_name(model, i: int) -> str:
    import mujoco

    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}"


def visual_geom_ids(model, groups: tuple[int, ...] | None = None) -> list[int]:
    """Geoms to draw: the given groups, else group 1 if the model has any (robosuite), else 0–2."""
    g = np.asarray(model.geom_group)
    if groups is None:
        groups = (1,) if np.any(g == 1) else (0, 1, 2)
    return [i for i in range(model.ngeom) if g[i] in groups and model.geom_rgba[i][3] > 0]


def _texture_id(model, matid: int) -> int:
    """The material's colour (RGB role) texture, -1 if none."""
    if matid < 0 or not hasattr(model, "mat_texid"):
        return -1
    return next((int(t) for t in np.atleast_1d(model.mat_texid[matid]) if t >= 0), -1)


def texture_image(model, tex: int) -> np.ndarray | None:
    """Texture `tex` as (H, W, 3) uint8 (a cube texture: its faces stacked vertically), None if not RGB."""
    adr, w, h, c = (int(x[tex]) for x in (model.tex_adr, model.tex_width, model.tex_height, model.tex_nchannel))
    if c < 3 or w * h == 0:
        return None
    return np.asarray(model.tex_data[adr: adr + w * h * c]).reshape(h, w, c)[..., :3]


def _texture_mean(model, matid: int) -> np.ndarray | None:
    tex = _texture_id(model, matid)
    img = texture_image(model, tex) if tex >= 0 else None
    if img is None:
        return None
    px = img.reshape(-1, 3)
    return px[::max(1, len(px) // 4096)].mean(axis=0) / 255.0  # a subsample is enough


def _sample(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Nearest-texel colours (N, 3) at uv (N, 2), wrapping (MuJoCo's v runs along the image rows)."""
    h, w = img.shape[:2]
    u, v = np.mod(uv[:, 0], 1.0), np.mod(uv[:, 1], 1.0)
    return img[np.minimum((v * h).astype(int), h - 1), np.minimum((u * w).astype(int), w - 1)]


def _face_colors(model, i: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(face centroids (F, 3), colours (F, 3) uint8) of a textured mesh geom at full resolution."""
    matid, mid = int(model.geom_matid[i]), int(model.geom_dataid[i])
    tex = _texture_id(model, matid)
    if tex < 0 or int(model.tex_type[tex]) != 0 or int(model.mesh_texcoordnum[mid]) == 0:
        return None  # only 2D textures map through mesh UVs
    img = texture_image(model, tex)
    if img is None:
        return None
    v, f = _mesh(model, i)
    fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
    ta, tn = int(model.mesh_texcoordadr[mid]), int(model.mesh_texcoordnum[mid])
    tc = np.asarray(model.mesh_texcoord[ta: ta + tn], float)
    ftc = np.asarray(model.mesh_facetexcoord[fa: fa + fn])
    uv = tc[ftc].mean(axis=1)  # a face's corners share one UV chart: its centroid UV is on the chart
    tint = np.asarray(model.mat_rgba[matid][:3], float)
    return v[f].mean(axis=1), np.clip(_sample(img, uv) * tint, 0, 255).astype(np.uint8)


def _vertex_colors(v: np.ndarray, f: np.ndarray, src: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Per-vertex colours of a (decimated) mesh: each face takes its nearest source face's colour,
    each vertex the mean of its faces'."""
    from scipy.spatial import cKDTree

    centroids, colors = src
    _, nearest = cKDTree(centroids).query(np.asarray(v, float)[f].mean(axis=1))
    fc = colors[nearest].astype(float)
    acc, n = np.zeros((len(v), 3)), np.zeros(len(v))
    for k in range(3):
        np.add.at(acc, f[:, k], fc)
        np.add.at(n, f[:, k], 1)
    return np.round(acc / np.maximum(n, 1)[:, None]).astype(np.uint8)


def _plane_texture(model, i: int, half: tuple[float, float]):
    """(uv (4, 2), image) for a plane geom with a 2D texture, tiled like MuJoCo (texrepeat per metre
    when texuniform, else over the plane)."""
    matid = int(model.geom_matid[i])
    tex = _texture_id(model, matid)
    if tex < 0 or int(model.tex_type[tex]) != 0:
        return None
    img = texture_image(model, tex)
    if img is None:
        return None
    rep = np.asarray(model.mat_texrepeat[matid], float)
    reps = rep * 2 * np.asarray(half) if model.mat_texuniform[matid] else rep
    uv = np.array([[0, 0], [reps[0], 0], [reps[0], reps[1]], [0, reps[1]]], float)
    step = max(1, max(img.shape[:2]) // MAX_TEXTURE_PX)
    tint = np.asarray(model.mat_rgba[matid][:3], float)
    return uv, np.clip(img[::step, ::step] * tint, 0, 255).astype(np.uint8)


_MESH = 7  # mujoco.mjtGeom.mjGEOM_MESH


def geom_rgba(model, i: int) -> tuple[float, float, float, float]:
    """One colour per geom (the ghost, viewers without vertex colours): for a textured mesh the mean of
    what its texture shows on it, not the atlas' black padding."""
    rgba = np.array(model.geom_rgba[i], dtype=float)
    matid = int(model.geom_matid[i])
    if matid >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
        rgba = np.array(model.mat_rgba[matid], dtype=float)
        src = _face_colors(model, i) if model.geom_type[i] == _MESH else None
        if src is not None:  # already tinted by mat_rgba
            rgba[:3] = src[1].mean(axis=0) / 255.0
        else:
            mean = _texture_mean(model, matid)
            if mean is not None:
                rgba[:3] *= mean
    return tuple(float(x) for x in np.clip(rgba, 0, 1))


def _primitive(model, i: int):
    """(vertices, faces) of a primitive geom, low-poly: the browser pays per face."""
    import mujoco
    import trimesh

    t, s = int(model.geom_type[i]), np.asarray(model.geom_size[i], dtype=float)
    T = mujoco.mjtGeom
    if t == T.mjGEOM_SPHERE:
        m = trimesh.creation.icosphere(subdivisions=1, radius=s[0])
    elif t == T.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
        m.apply_scale(s[:3])
    elif t == T.mjGEOM_CAPSULE:
        m = trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[12, 6])
    elif t == T.mjGEOM_CYLINDER:
        m = trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=16)
    elif t == T.mjGEOM_BOX:
        m = trimesh.creation.box(extents=2 * s[:3])
    elif t == T.mjGEOM_PLANE:
        hx, hy = (s[0] or 5.0), (s[1] or 5.0)  # 0 means infinite in MuJoCo
        v = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]], float)
        return v, np.array([[0, 1, 2], [0, 2, 3]])
    else:
        return None  # heightfields, SDFs: not drawn
    return np.asarray(m.vertices), np.asarray(m.faces)


def _mesh(model, i: int):
    mid = int(model.geom_dataid[i])
    va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
    fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
    return np.asarray(model.mesh_vert[va: va + vn], float), np.asarray(model.mesh_face[fa: fa + fn])


def _decimate(v: np.ndarray, f: np.ndarray, target: int):
    if len(f) <= target:
        return v, f
    import fast_simplification
    import trimesh

    # Textured meshes repeat vertices along UV seams: unmerged, the decimator can only drop whole
    # triangles (a speckled surface). Merging first lets it collapse edges.
    m = trimesh.Trimesh(v, f, process=True)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    if len(f) <= target:
        return v, f

    v2, f2 = fast_simplification.simplify(v.astype(np.float32), f.astype(np.int64),
                                          target_reduction=1.0 - target / len(f))
    return (v2, f2) if len(f2) else (v, f)


def model_hash(model, geom_ids: list[int], face_budget: int) -> str:
    h = hashlib.sha1(f"v{CACHE_VERSION}:{face_budget}:{geom_ids}".encode())
    for arr in (model.geom_type, model.geom_size, model.geom_dataid, model.geom_rgba, model.geom_pos,
                model.geom_quat, model.geom_bodyid, model.mesh_vertadr, model.mesh_faceadr, model.mesh_vert,
                model.mesh_face, model.mat_rgba, model.geom_matid, model.mat_texid, model.tex_adr):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:20]


def _default_cache() -> Path:
    from core.paths import cache_dir

    return cache_dir() / "scene"


def extract_scene(model, face_budget: int = DEFAULT_FACE_BUDGET, groups: tuple[int, ...] | None = None,
                  cache: Path | str | None | bool = True) -> SceneMeshes:
    """All visual geoms of `model` as meshes, decimated to about `face_budget` faces in total.
    `cache=True` uses the default cache dir, a path another one, False/None none."""
    import mujoco

    ids = visual_geom_ids(model, groups)
    cache_file = None
    if cache:
        root = _default_cache() if cache is True else Path(cache)
        cache_file = root / f"{model_hash(model, ids, face_budget)}.npz"
        if cache_file.exists():
            return load_scene(cache_file)
    raw = []
    for i in ids:
        vf = _mesh(model, i) if model.geom_type[i] == mujoco.mjtGeom.mjGEOM_MESH else _primitive(model, i)
        if vf is not None:
            raw.append((i, *vf))
    total = sum(len(f) for _, _, f in raw)
    scale = min(1.0, face_budget / max(total, 1))
    geoms = []
    for i, v, f in raw:
        v, f = _decimate(v, f, max(MIN_FACES, int(len(f) * scale)))
        g = GeomMesh(
            name=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom{i}",
            body=_body_name(model, int(model.geom_bodyid[i])) if model.geom_bodyid[i] else "world",
            vertices=np.asarray(v, np.float32), faces=np.asarray(f, np.uint32), rgba=geom_rgba(model, i),
            pos=np.array(model.geom_pos[i], float), wxyz=np.array(model.geom_quat[i], float))
        if model.geom_type[i] == _MESH and (src := _face_colors(model, i)) is not None:
            g.colors = _vertex_colors(g.vertices, g.faces, src)
        elif model.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE:
            half = tuple(float(x) for x in g.vertices.max(axis=0)[:2])
            if (tiled := _plane_texture(model, i, half)) is not None:
                g.uv, g.texture = tiled
                g.rgba = (1.0, 1.0, 1.0, g.rgba[3])  # the image carries the colour
        geoms.append(g)
    body_ids = sorted({int(model.geom_bodyid[i]) for i, _, _ in raw})
    scene = SceneMeshes(geoms, [_body_name(model, b) if b else "world" for b in body_ids],
                        np.array(body_ids, int), total)
    if cache_file is not None:
        save_scene(scene, cache_file)
    return scene


def save_scene(scene: SceneMeshes, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    g = scene.geoms
    arrays = dict(
        names=np.array([x.name for x in g]), bodies=np.array([x.body for x in g]),
        nv=np.array([len(x.vertices) for x in g], int), nf=np.array([len(x.faces) for x in g], int),
        vertices=np.concatenate([x.vertices for x in g]) if g else np.zeros((0, 3), np.float32),
        faces=np.concatenate([x.faces for x in g]) if g else np.zeros((0, 3), np.uint32),
        rgba=np.array([x.rgba for x in g]).reshape(-1, 4), pos=np.array([x.pos for x in g]).reshape(-1, 3),
        wxyz=np.array([x.wxyz for x in g]).reshape(-1, 4), body_names=np.array(scene.bodies),
        body_ids=scene.body_ids, source_faces=np.array(scene.source_faces),
        has_colors=np.array([x.colors is not None for x in g], bool),
        colors=np.concatenate([x.colors if x.colors is not None else np.zeros((len(x.vertices), 3), np.uint8)
                               for x in g]) if g else np.zeros((0, 3), np.uint8))
    for k, x in enumerate(g):  # few geoms (the floor) carry a texture: one entry each
        if x.texture is not None:
            arrays[f"uv{k}"], arrays[f"texture{k}"] = x.uv, x.texture
    from core.paths import unique_tmp

    tmp = unique_tmp(path)  # several processes may share the cache
    np.savez(tmp, **arrays)
    tmp.replace(path)


def load_scene(path: Path) -> SceneMeshes:
    z = np.load(path)
    vo, fo = np.concatenate([[0], np.cumsum(z["nv"])]), np.concatenate([[0], np.cumsum(z["nf"])])
    geoms = [GeomMesh(str(z["names"][k]), str(z["bodies"][k]), z["vertices"][vo[k]:vo[k + 1]],
                      z["faces"][fo[k]:fo[k + 1]], tuple(float(x) for x in z["rgba"][k]), z["pos"][k], z["wxyz"][k],
                      colors=z["colors"][vo[k]:vo[k + 1]] if z["has_colors"][k] else None,
                      uv=z.get(f"uv{k}"), texture=z.get(f"texture{k}"))
             for k in range(len(z["nv"]))]
    return SceneMeshes(geoms, [str(b) for b in z["body_names"]], z["body_ids"], int(z["source_faces"]))


def body_poses(data, scene: SceneMeshes) -> tuple[np.ndarray, np.ndarray]:
    """World poses of the scene's bodies: positions (B, 3) and quaternions wxyz (B, 4), copies."""
    return np.array(data.xpos[scene.body_ids]), np.array(data.xquat[scene.body_ids])

