"""OBJ and PLY in and out, never reordering or merging vertices (trimesh with process=False), and
the topology check every entry point runs before any work."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .files import atomic_path, temporary_beside
from .surface import vertex_normals
from .template import load_template
from .validate import TopologyError, as_body

__all__ = [
    "TopologyError",
    "read_mesh",
    "read_template_mesh",
    "write_like",
    "write_mesh",
    "write_pc2",
]

FORMATS = (".obj", ".ply")


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float32, faces (F, 3) int64) exactly as stored in an OBJ or PLY file. A
    file of points only gives no faces; one that cannot be read is a ValueError naming it."""
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ValueError(
            f"{path}: unsupported mesh format {path.suffix!r}; use one of {', '.join(FORMATS)}"
        )
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such mesh file")
    try:
        mesh = trimesh.load(path, process=False, maintain_order=True)
    except Exception as e:  # trimesh's parsers raise many kinds; all mean the same here
        raise ValueError(f"{path}: not a readable {path.suffix[1:].upper()} mesh ({e})") from e
    if isinstance(mesh, trimesh.Scene):
        mesh = mesh.dump(concatenate=True) if mesh.geometry else None
    vertices = getattr(mesh, "vertices", None)
    if vertices is None or len(vertices) == 0:
        raise ValueError(f"{path}: the file holds no vertices")
    faces = getattr(mesh, "faces", None)
    faces = np.zeros((0, 3), dtype=np.int64) if faces is None else np.asarray(faces, np.int64)
    return np.asarray(vertices, dtype=np.float32), faces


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


_PC2_HEADER = np.dtype(
    [
        ("magic", "S12"),
        ("version", "<i4"),
        ("points", "<i4"),
        ("start", "<f4"),
        ("rate", "<f4"),
        ("samples", "<i4"),
    ]
)


class PC2Writer:
    """A PC2 point cache written frame by frame, whole or not at all: ``with PC2Writer(path, n,
    points, start) as pc2: pc2.write(frames)`` for (k, points, 3) object-space frames, n in all.
    Frames go to a temporary file beside ``path``, renamed into place once all n are there; an
    error, or too few frames, leaves ``path`` as it was."""

    def __init__(self, path: str | Path, n_frames: int, n_points: int, start: float, rate=1.0):
        self.path, self.n_frames, self.n_points = Path(path), n_frames, n_points
        self.header = np.zeros(1, dtype=_PC2_HEADER)
        self.header[0] = (b"POINTCACHE2\0", 1, n_points, start, rate, n_frames)
        self.written = 0

    def __enter__(self) -> PC2Writer:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = temporary_beside(self.path)
        self._file = open(self.tmp, "wb")  # noqa: SIM115 (closed in __exit__)
        self._file.write(self.header.tobytes())
        return self

    def write(self, frames: np.ndarray) -> None:
        frames = np.asarray(frames)
        if frames.shape[1:] != (self.n_points, 3) or self.written + len(frames) > self.n_frames:
            raise ValueError(f"{self.path}: frames of shape {frames.shape} do not fit the cache")
        self._file.write(np.ascontiguousarray(frames, dtype="<f4").tobytes())
        self.written += len(frames)

    def __exit__(self, kind, error, tb) -> None:
        self._file.close()
        complete = self.written == self.n_frames
        if kind is None and complete:
            os.replace(self.tmp, self.path)
            return
        self.tmp.unlink(missing_ok=True)
        if kind is None:
            raise ValueError(f"{self.path}: {self.written} of {self.n_frames} frames written")


def write_pc2(path: str | Path, frames: np.ndarray, start: float, rate: float = 1.0) -> Path:
    """A PC2 point cache of (T, V, 3) object-space frames (Blender's Mesh Cache modifier reads it),
    whole or not at all: frame ``start`` first, ``rate`` frames per sample."""
    frames = np.asarray(frames)
    with PC2Writer(path, len(frames), frames.shape[1], start, rate) as pc2:
        pc2.write(frames)
    return Path(path)


def write_like(path: str | Path, verts: np.ndarray, like: str | Path) -> Path:
    """Write ``verts`` (V, 3) as a copy of the mesh file ``like`` (same format), whole or not at
    all: its faces, UVs, materials and groups as they are, and normals where it had them,
    recomputed for the new shape. An OBJ is rewritten line by line (its ``v`` and ``vn`` lines
    replaced, its material library copied beside the output when it is not there); a PLY keeps
    every vertex property through trimesh."""
    import shutil

    path, like = Path(path), Path(like)
    if path.suffix.lower() != like.suffix.lower():
        raise ValueError(f"{path}: write it as {like.suffix}, the format of {like}")
    verts = np.asarray(verts, dtype=np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    if like.suffix.lower() == ".ply":
        import trimesh

        mesh = trimesh.load(like, process=False, maintain_order=True, force="mesh")
        if len(mesh.vertices) != len(verts):
            raise ValueError(f"{like} has {len(mesh.vertices)} vertices, the result {len(verts)}")
        mesh.vertices = verts
        with atomic_path(path) as tmp:
            tmp.write_bytes(mesh.export(file_type="ply"))
        return path
    text = _obj_like(like.read_text(errors="replace"), verts, like)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    for lib in _material_libraries(text):
        src, dst = like.parent / lib, path.parent / lib
        if src.is_file() and not dst.exists():
            shutil.copyfile(src, dst)
    return path


def _obj_like(text: str, verts: np.ndarray, like: Path) -> str:
    """The OBJ ``text`` with its vertices moved to ``verts`` and its normals recomputed."""
    lines = text.splitlines()
    n_v = sum(1 for ln in lines if ln.startswith("v "))
    if n_v != len(verts):
        raise ValueError(f"{like} has {n_v} vertices, the result {len(verts)}")
    faces, normal_of = [], {}  # vn index -> the vertex it belongs to (its first use)
    for ln in lines:
        if ln.startswith("f "):
            corners = [c.split("/") for c in ln.split()[1:]]
            idx = [int(c[0]) - 1 if int(c[0]) > 0 else n_v + int(c[0]) for c in corners]
            faces += [(idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1)]
            for c, i in zip(corners, idx, strict=True):
                if len(c) == 3 and c[2]:
                    normal_of.setdefault(int(c[2]) - 1, i)
    normals = vertex_normals(verts, np.asarray(faces, dtype=np.int64).reshape(-1, 3))
    out, k_v, k_n = [], 0, 0
    for ln in lines:
        if ln.startswith("v "):
            out.append("v {:.7g} {:.7g} {:.7g}".format(*verts[k_v]))
            k_v += 1
        elif ln.startswith("vn "):
            out.append("vn {:.6f} {:.6f} {:.6f}".format(*normals[normal_of.get(k_n, 0)]))
            k_n += 1
        else:
            out.append(ln)
    return "\n".join(out) + "\n"


def _material_libraries(text: str) -> list[str]:
    return [ln.split(None, 1)[1].strip() for ln in text.splitlines() if ln.startswith("mtllib ")]
