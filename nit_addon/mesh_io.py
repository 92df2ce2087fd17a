"""OBJ and PLY in and out, never reordering or merging vertices (trimesh with process=False), and
the topology check every entry point runs before any work."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .files import atomic_path
from .template import load_template
from .validate import TopologyError, as_body

__all__ = ["TopologyError", "read_mesh", "read_template_mesh", "write_mesh", "write_pc2"]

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
    data = mesh.export(file_type=suffix[1:], **({"digits": 7} if suffix == ".obj" else {}))
    with atomic_path(path) as tmp:
        tmp.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path


def write_pc2(path: str | Path, frames: np.ndarray, start: float, rate: float = 1.0) -> Path:
    """A PC2 point cache of (T, V, 3) object-space frames (Blender's Mesh Cache modifier reads it),
    whole or not at all: frame ``start`` first, ``rate`` frames per sample."""
    frames = np.asarray(frames)
    t, v, _ = frames.shape
    header = np.zeros(
        1,
        dtype=[
            ("magic", "S12"),
            ("version", "<i4"),
            ("points", "<i4"),
            ("start", "<f4"),
            ("rate", "<f4"),
            ("samples", "<i4"),
        ],
    )
    header[0] = (b"POINTCACHE2\0", 1, v, start, rate, t)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(header.tobytes())
        f.write(np.ascontiguousarray(frames, dtype="<f4").tobytes())
    return path
