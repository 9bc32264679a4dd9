"""A scene geom as binary glTF (GLB) for web viewers: vertex colours or a tiled texture, one material.

Written by hand rather than through trimesh: trimesh's export gives vertex-coloured meshes no material,
and glTF's default material is fully metallic (near black without an environment map) and single-sided
(decimation leaves some faces flipped)."""

from __future__ import annotations

import io
import json
import struct

import numpy as np

from core.sim.scene import GeomMesh


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def geom_glb(g: GeomMesh) -> bytes:
    """One mesh, one non-metallic double-sided material. Vertex colours are stored linear, as glTF
    defines them; a texture image stays sRGB."""
    from PIL import Image

    v = np.ascontiguousarray(g.vertices, np.float32)
    f = np.ascontiguousarray(g.faces, np.uint32)
    blobs, views, accessors = [], [], []

    def add(data: bytes, target: int | None = None) -> int:
        offset = sum(len(b) for b in blobs)
        blobs.append(data + b"\0" * (-len(data) % 4))
        view = {"buffer": 0, "byteOffset": offset, "byteLength": len(data)}
        views.append({**view, "target": target} if target else view)
        return len(views) - 1

    def accessor(arr: np.ndarray, kind: str, ctype: int, target: int, minmax: bool = False) -> int:
        acc = {"bufferView": add(arr.tobytes(), target), "componentType": ctype, "count": len(arr), "type": kind}
        if minmax:
            acc.update(min=arr.min(axis=0).tolist(), max=arr.max(axis=0).tolist())
        accessors.append(acc)
        return len(accessors) - 1

    attrs = {"POSITION": accessor(v, "VEC3", 5126, 34962, minmax=True)}
    if g.colors is not None:
        col = np.concatenate([_srgb_to_linear(g.colors), np.ones((len(v), 1))], axis=1).astype(np.float32)
        attrs["COLOR_0"] = accessor(col, "VEC4", 5126, 34962)
    pbr = {"baseColorFactor": [1.0, 1.0, 1.0, float(g.rgba[3])] if g.colors is not None or g.texture is not None
           else [*_srgb_to_linear(np.array(g.rgba[:3]) * 255).tolist(), float(g.rgba[3])],
           "metallicFactor": 0.0, "roughnessFactor": 0.9}
    extra: dict = {}
    if g.texture is not None and g.uv is not None:
        attrs["TEXCOORD_0"] = accessor(np.ascontiguousarray(g.uv, np.float32), "VEC2", 5126, 34962)
        png = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(g.texture, np.uint8)).save(png, format="PNG")
        extra = {"images": [{"bufferView": add(png.getvalue()), "mimeType": "image/png"}],
                 "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}],
                 "textures": [{"source": 0, "sampler": 0}]}
        pbr["baseColorTexture"] = {"index": 0}
    indices = accessor(f.reshape(-1), "SCALAR", 5125, 34963)
    material = {"pbrMetallicRoughness": pbr, "doubleSided": True,
                **({"alphaMode": "BLEND"} if g.rgba[3] < 0.999 else {})}
    bin_chunk = b"".join(blobs)
    doc = {"asset": {"version": "2.0", "generator": "vlalens"}, "scene": 0, "scenes": [{"nodes": [0]}],
           "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": attrs, "indices": indices, "material": 0}]}],
           "materials": [material], "accessors": accessors, "bufferViews": views,
           "buffers": [{"byteLength": len(bin_chunk)}], **extra}
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(bin_chunk)
    return (struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(bin_chunk), 0x004E4942) + bin_chunk)
