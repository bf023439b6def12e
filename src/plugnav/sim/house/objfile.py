"""MiniWorld's OBJ mesh reading, vectorised with numpy (pure numpy: no MiniWorld or GL import here).

``read_obj`` returns exactly the arrays that ``miniworld.objmesh.ObjMesh.__init__`` builds face by
face in Python (same parsing rules, same material order, same float32 rounding, same re-centring,
including its use of the per-axis minimum of the maxima), in a fraction of the time: the 5,192-face
ball meshes took ~0.07 s each. ``render.py`` installs it into MiniWorld; a test compares the two.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from plugnav.errors import PlugnavError

WHITE = (1.0, 1.0, 1.0)  # MiniWorld's colour for faces whose material is empty


@dataclass(frozen=True, eq=False)
class ObjArrays:
    verts: np.ndarray  # (F, 3, 3) float32, re-centred: base at y = 0, centred in x and z
    texcs: np.ndarray  # (F, 3, 2) float32
    norms: np.ndarray  # (F, 3, 3) float32
    colors: np.ndarray  # (F, 3, 3) float32, the material's diffuse colour Kd
    chunks: tuple[tuple[str, int, int], ...]  # (material name, first face, end face), faces sorted by material
    min_coords: np.ndarray  # (3,) float32 extents after re-centring
    max_coords: np.ndarray


def _floats(tokens: list[str]) -> list[float]:
    return [float(t) for t in tokens]


def read_obj(path: str, materials: dict[str, Any]) -> ObjArrays:
    """Read a triangle-only OBJ file as MiniWorld does.

    Args:
        path: the ``.obj`` file.
        materials: MiniWorld's material table for it (``ObjMesh._load_mtl``); ``""`` is the default.

    Raises:
        PlugnavError: a face is not a triangle, or a vertex reference is not ``v/t/n`` or ``v//n``.
    """
    verts: list[list[float]] = []
    texs: list[list[float]] = []
    normals: list[list[float]] = []
    refs: list[list[int]] = []  # per face: v, t, n for each corner (t = 0: no texture coordinate)
    face_mtls: list[str] = []
    current = ""
    with open(path) as handle:
        for raw in handle:
            line = raw.rstrip(" \r\n")
            if line.startswith("#") or line == "":
                continue
            tokens = [t for t in line.split(" ") if t]
            prefix, rest = tokens[0], tokens[1:]
            if prefix == "v":
                verts.append(_floats(rest))
            elif prefix == "vt":
                texs.append(_floats(rest))
            elif prefix == "vn":
                normals.append(_floats(rest))
            elif prefix == "usemtl":
                current = rest[0] if rest[0] in materials else ""
            elif prefix == "f":
                if len(rest) != 3:
                    raise PlugnavError(f"{path}: only triangle faces are supported, got {line!r}")
                face: list[int] = []
                for token in rest:
                    indices = [int(i) for i in token.split("/") if i != ""]
                    if len(indices) == 3:
                        face.extend(indices)
                    elif len(indices) == 2:  # v//n (MiniWorld reads any two indices as v and n)
                        face.extend((indices[0], 0, indices[1]))
                    else:
                        raise PlugnavError(f"{path}: face corner {token!r} is not v/t/n or v//n")
                refs.append(face)
                face_mtls.append(current)

    order = sorted(range(len(face_mtls)), key=face_mtls.__getitem__)  # stable, as MiniWorld's faces.sort
    names = [face_mtls[i] for i in order]
    index = np.array(refs, dtype=np.int64).reshape(-1, 3, 3)[order]
    v_idx, t_idx, n_idx = index[..., 0], index[..., 1], index[..., 2]

    list_verts = np.asarray(verts, dtype=np.float64)[v_idx - 1].astype(np.float32)
    list_norms = np.asarray(normals, dtype=np.float64)[n_idx - 1].astype(np.float32)
    list_texcs = np.zeros((len(order), 3, 2), dtype=np.float32)
    has_tex = t_idx != 0
    if has_tex.any():
        list_texcs[has_tex] = np.asarray(texs, dtype=np.float64)[t_idx[has_tex] - 1].astype(np.float32)
    kd = {name: (materials[name]["Kd"] if materials[name] else np.array(WHITE)) for name in set(names)}
    list_color = np.repeat(np.array([kd[n] for n in names], dtype=np.float64)[:, None, :], 3, axis=1)
    list_color = list_color.astype(np.float32)

    chunks: list[tuple[str, int, int]] = []
    for face, name in enumerate(names):
        if not chunks or chunks[-1][0] != name:
            if chunks:
                chunks[-1] = (chunks[-1][0], chunks[-1][1], face)
            chunks.append((name, face, len(names)))

    # Re-centre exactly as MiniWorld: note its "max" is the per-axis minimum of the per-corner maxima.
    min_coords = list_verts.min(axis=0).min(axis=0)
    max_coords = list_verts.max(axis=0).min(axis=0)
    mean_coords = (min_coords + max_coords) / 2
    list_verts[:, :, 1] -= min_coords[1]
    list_verts[:, :, 0] -= mean_coords[0]
    list_verts[:, :, 2] -= mean_coords[2]
    return ObjArrays(
        verts=list_verts,
        texcs=list_texcs,
        norms=list_norms,
        colors=list_color,
        chunks=tuple(chunks),
        min_coords=list_verts.min(axis=0).min(axis=0),
        max_coords=list_verts.max(axis=0).max(axis=0),
    )
