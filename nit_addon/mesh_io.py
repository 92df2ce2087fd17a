"""OBJ and PLY in and out, never reordering or merging vertices (trimesh with process=False), and
the topology check every entry point runs before any work."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .template import load_template
from .validate import TopologyError, as_body

__all__ = ["TopologyError", "read_mesh", "read_template_mesh", "write_mesh"]

FORMATS = (".obj", ".ply")


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float32, faces (F, 3) int64) exactly as stored in an OBJ or PLY file."""
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ValueError(
            f"{path}: unsupported mesh format {path.suffix!r}; use one of {', '.join(FORMATS)}"
        )
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such mesh file")
    mesh = trimesh.load(path, process=False, maintain_order=True, force="mesh")
    return np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.int64)


def read_template_mesh(path: str | Path) -> np.ndarray:
    """(13718, 3) float32 vertices of a mesh file on the template topology (see
    validate.as_body)."""
    verts, _ = read_mesh(path)
    return as_body(verts, what=str(path))


def write_mesh(path: str | Path, verts: np.ndarray, faces: np.ndarray | None = None) -> Path:
    """Write an OBJ or PLY (by suffix) atomically: a temporary file renamed into place. faces
    default to the template's."""
    import trimesh

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(
            f"{path}: unsupported mesh format {path.suffix!r}; use one of {', '.join(FORMATS)}"
        )
    faces = load_template().faces if faces is None else faces
    mesh = trimesh.Trimesh(np.asarray(verts, dtype=np.float64), np.asarray(faces), process=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}{suffix}")
    try:
        data = mesh.export(file_type=suffix[1:], **({"digits": 7} if suffix == ".obj" else {}))
        tmp.write_bytes(data if isinstance(data, bytes) else data.encode())
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
