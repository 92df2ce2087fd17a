"""Characters on any mesh: NIT's template registered onto a user's mesh, both ways.

``register(vertices, faces)`` fits the template onto one humanoid mesh (``fitting``) and returns a
``Registration``, which holds
- each template vertex as a point on the user's surface (a triangle and barycentric coordinates),
  so that any mesh with the same faces (another character made on that mesh, every frame of an
  animated one) is read as a template body: ``read``;
- the template's inner pieces (mouth, eyes) bound to its body, so that a read body is whole.

Each user vertex is attached to the template body read from its own mesh (``bind``: offsets from
its nearest template vertices in their frames), so that a result on the template carries back
onto the user's vertices: clothes, hair and anything else the template lacks follow the body.

Reading and carrying back need numpy and scipy only; fitting needs torch.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .files import atomic_path
from .surface import Follower, face_normals, nearest_vertices
from .template import N_VERTICES, load_template

FORMAT = "nit-registration 1"
MIN_VERTICES = 300
MAX_VERTICES = 200_000
# the fitted body's mean distance from the mesh, both ways, over which the mesh is not taken for a
# human body (measured: anny bodies in rest poses 5-7 mm, a box over 40 mm)
MAX_BODY_RESIDUAL_MM = 15.0
K_BIND = 4  # the template vertices a user vertex follows
K_INNER = 4  # the body vertices an inner template vertex (mouth, eyes) follows
MAX_ON_SURFACE_M = 0.004  # a fitted template vertex farther from the mesh is not read from it


class RegistrationError(ValueError):
    """A mesh that NIT cannot register: not a human body, or a body it could not fit."""


def triangles(faces, n_vertices: int | None = None) -> np.ndarray:
    """(F, 3) int64 triangles from triangles, quads or a list of polygons (fans), checked: every
    index a vertex of the mesh."""
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        polys = faces
    else:
        polys = list(faces)
    if isinstance(polys, np.ndarray):
        if polys.shape[1] < 3 or not np.issubdtype(polys.dtype, np.integer):
            raise ValueError(f"faces: expected (F, 3) or (F, 4) integer indices, got {polys.shape}")
        f = polys.astype(np.int64)
        tris = np.concatenate([f[:, [0, k, k + 1]] for k in range(1, f.shape[1] - 1)])
    else:
        out = []
        for p in polys:
            p = [int(i) for i in p]
            if len(p) < 3:
                raise ValueError(f"faces: a polygon needs 3 corners or more, got {p}")
            out.extend((p[0], p[k], p[k + 1]) for k in range(1, len(p) - 1))
        tris = np.asarray(out, dtype=np.int64).reshape(-1, 3)
    if len(tris) == 0:
        raise ValueError("faces: the mesh has no faces")
    if n_vertices is not None and (tris.min() < 0 or tris.max() >= n_vertices):
        raise ValueError(
            f"faces: indices must be vertices 0-{n_vertices - 1}, found {int(tris.min())}-"
            f"{int(tris.max())}"
        )
    return tris


def topology_key(faces: np.ndarray, n_vertices: int) -> str:
    """Names a topology: its vertex count and triangles."""
    h = hashlib.sha1(np.ascontiguousarray(faces, dtype=np.int64).tobytes()).hexdigest()[:16]
    return f"{n_vertices}:{h}"


@dataclass
class Registration:
    """The template on one mesh topology (``register``). ``read`` makes a template body of any
    mesh with these faces; ``bind`` attaches such a mesh's vertices to it, to carry results
    back."""

    n_vertices: int  # the user mesh's
    faces: np.ndarray  # (F, 3) int64, the user mesh's triangles
    read_faces: np.ndarray  # (13718,) int64: the user triangle under each template vertex
    read_bary: np.ndarray  # (13718, 3) float64 barycentric coordinates on it
    inner: np.ndarray  # (P,) the template's inner-piece vertices (mouth, eyes)
    inner_nearest: np.ndarray  # (P, K_INNER) the body vertices they follow
    inner_weights: np.ndarray  # (P, K_INNER)
    inner_local: np.ndarray  # (P, K_INNER, 3) their offsets in those vertices' frames
    residual_mm: float  # the template body's mean distance from the mesh's surface
    body_residual_mm: float  # the fitted rig body's, both ways, before refinement
    seconds: float  # how long the fit took
    _follower: Follower | None = field(default=None, repr=False)

    @property
    def key(self) -> str:
        return topology_key(self.faces, self.n_vertices)

    def check_mesh(self, verts: np.ndarray, what: str) -> None:
        if len(verts) != self.n_vertices:
            raise ValueError(
                f"{what} has {len(verts)} vertices, but its registration is for a mesh of "
                f"{self.n_vertices}: register this mesh (its topology is another)"
            )

    def read(self, verts) -> np.ndarray:
        """(13718, 3) float64: the template body of a mesh with these faces (any character
        made on it, in any pose)."""
        v = np.asarray(verts, dtype=np.float64)
        self.check_mesh(v, "the mesh")
        tri = v[self.faces[self.read_faces]]  # (13718, 3 corners, 3)
        out = np.einsum("vc,vci->vi", self.read_bary, tri)
        out[self.inner] = self._inner_follower().apply(out)
        return out

    def _inner_follower(self) -> Follower:
        if self._follower is None:
            self._follower = Follower.restored(
                load_template().faces,
                N_VERTICES,
                self.inner_nearest,
                self.inner_weights,
                self.inner_local,
            )
        return self._follower

    def bind(self, verts) -> Binding:
        """The mesh's own vertices attached to the template body read from it: ``Binding.apply``
        carries a result on the template back onto them."""
        v = np.asarray(verts, dtype=np.float64)
        return Binding(self.read(v), v)

    def save(self, path) -> Path:
        """Write it to ``path`` (.npz), whole or not at all."""
        path = Path(path)
        with atomic_path(path, suffix=".npz") as tmp:
            self._write(tmp)
        return path

    def to_bytes(self) -> bytes:
        """The saved file's bytes (for storing it inside a .blend)."""
        import io

        buf = io.BytesIO()
        self._write(buf)
        return buf.getvalue()

    def _write(self, target) -> None:
        meta = {
            "format": FORMAT,
            "n_vertices": self.n_vertices,
            "residual_mm": self.residual_mm,
            "body_residual_mm": self.body_residual_mm,
            "seconds": self.seconds,
            "template_vertices": N_VERTICES,
        }
        np.savez_compressed(
            target,
            faces=self.faces.astype(np.int32),
            read_faces=self.read_faces.astype(np.int32),
            read_bary=self.read_bary.astype(np.float32),
            inner=self.inner.astype(np.int32),
            inner_nearest=self.inner_nearest.astype(np.int32),
            inner_weights=self.inner_weights.astype(np.float32),
            inner_local=self.inner_local.astype(np.float32),
            meta_json=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        )


class Binding:
    """A mesh's vertices following the template body read from it (``Registration.bind``)."""

    def __init__(self, template_body: np.ndarray, verts: np.ndarray):
        dist, nearest = nearest_vertices(template_body, verts, K_BIND)
        self.follower = Follower(template_body, load_template().faces, verts, dist, nearest)

    def apply(self, result: np.ndarray) -> np.ndarray:
        """(13718, 3) a result on the template -> (V, 3) float64 on the mesh's own vertices."""
        return self.follower.apply(result)


def load_registration(path) -> Registration:
    """Read a registration saved by ``Registration.save``; a ValueError says what is wrong with
    a file that is not one (nothing in it runs: arrays only, no pickles)."""
    import io
    import zipfile
    import zlib

    src = io.BytesIO(path) if isinstance(path, bytes | bytearray) else path
    try:
        with np.load(src, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        meta = json.loads(a["meta_json"].tobytes().decode())
    except (
        OSError,
        ValueError,
        KeyError,
        EOFError,
        NotImplementedError,
        zipfile.BadZipFile,
        zlib.error,
    ) as e:
        raise ValueError(
            f"{path if not isinstance(path, bytes) else 'data'} is not a NIT "
            f"registration file ({e})"
        ) from e
    if meta.get("format") != FORMAT or meta.get("template_vertices") != N_VERTICES:
        raise ValueError(f"not a {FORMAT} file for the {N_VERTICES}-vertex template: {meta}")
    n = int(meta["n_vertices"])
    reg = Registration(
        n_vertices=n,
        faces=a["faces"].astype(np.int64),
        read_faces=a["read_faces"].astype(np.int64),
        read_bary=a["read_bary"].astype(np.float64),
        inner=a["inner"].astype(np.int64),
        inner_nearest=a["inner_nearest"].astype(np.int64),
        inner_weights=a["inner_weights"].astype(np.float64),
        inner_local=a["inner_local"].astype(np.float64),
        residual_mm=float(meta["residual_mm"]),
        body_residual_mm=float(meta["body_residual_mm"]),
        seconds=float(meta["seconds"]),
    )
    ok = (
        reg.read_faces.shape == (N_VERTICES,)
        and reg.read_bary.shape == (N_VERTICES, 3)
        and reg.faces.ndim == 2
        and reg.faces.shape[1] == 3
        and len(reg.faces)
        and 0 <= reg.faces.min()
        and reg.faces.max() < n
        and 0 <= reg.read_faces.min()
        and reg.read_faces.max() < len(reg.faces)
        and np.isfinite(reg.read_bary).all()
        and np.isfinite(reg.inner_local).all()
    )
    if not ok:
        raise ValueError(f"{path} is a damaged NIT registration file (its arrays do not agree)")
    return reg


def check_mesh_vertices(verts, what: str) -> np.ndarray:
    """A user mesh's vertices as float64 (V, 3), or a ValueError: shape, NaN, units (any count)."""
    from .validate import finite_metres

    if hasattr(verts, "detach"):
        verts = verts.detach().cpu().numpy()
    v = np.asarray(verts)
    if v.ndim != 2 or v.shape[1] != 3 or not np.issubdtype(v.dtype, np.floating):
        raise ValueError(
            f"{what}: expected (vertices, 3) float coordinates, got {v.shape} {v.dtype}"
        )
    return finite_metres(v, what)


def register(vertices, faces, *, progress=None) -> Registration:
    """Fit NIT's template onto one humanoid mesh of any topology: (V, 3) metres, Z up, anywhere in
    the scene and turned any way about Z, best in a rest pose (A-pose or T-pose); faces (F, 3)
    triangles, (F, 4) quads or a list of polygons. 300 to 200,000 vertices; extra pieces (eyes,
    teeth, hair, clothes) are fine. ``progress(fraction)`` is called as it goes (it may raise to
    stop). Raises RegistrationError (a ValueError) for a mesh that no human body fits (a box, a
    car), with the residual, and ValueError for bad input. 30-50 s on two CPU cores."""
    v = check_mesh_vertices(vertices, "the mesh to register")
    if not MIN_VERTICES <= len(v) <= MAX_VERTICES:
        raise ValueError(
            f"the mesh to register has {len(v)} vertices; NIT registers meshes of "
            f"{MIN_VERTICES:,} to {MAX_VERTICES:,} (and takes the {N_VERTICES}-vertex template and "
            "the 19158-vertex MakeHuman base mesh as they are)"
        )
    f = triangles(faces, len(v))
    from .fitting import fit_template
    from .surface import Surface

    fit = fit_template(v, f, progress)
    if fit.rig_residual_mm > MAX_BODY_RESIDUAL_MM:
        raise RegistrationError(
            f"no human body fits this mesh: the best fit is {fit.rig_residual_mm:.1f} mm from it "
            f"on average (a human body in a rest pose fits within {MAX_BODY_RESIDUAL_MM:.0f} mm). "
            "If it is a human in a hard pose, register it in its rest pose (A or T)"
        )
    t = load_template()
    face, bary, _, dist = Surface(v, f).closest(fit.vertices)
    # read from the mesh: the body's vertices that lie on it. The inner pieces (mouth, eyes) and
    # what the mesh lacks (toes on a toeless mesh: projected, they would collapse) follow the
    # body vertices near them, as the fit placed them
    follows = (t.components != 0) | (dist > MAX_ON_SURFACE_M)
    read = np.einsum("vc,vci->vi", bary, v[f[face]])
    # and vertices that projection merges (two onto one point of a crease): they follow too
    area = np.linalg.norm(face_normals(read, t.faces), axis=1)
    follows[t.faces[area < 1e-9].ravel()] = True
    inner = np.flatnonzero(follows)
    on = np.flatnonzero(~follows)
    d, near = nearest_vertices(read[on], fit.vertices[inner], K_INNER)
    near = on[near]
    follower = Follower(read, t.faces, fit.vertices[inner], d, near)
    return Registration(
        n_vertices=len(v),
        faces=f,
        read_faces=face,
        read_bary=bary,
        inner=inner,
        inner_nearest=near,
        inner_weights=follower.weights,
        inner_local=follower.local,
        residual_mm=fit.residual_mm,
        body_residual_mm=fit.rig_residual_mm,
        seconds=fit.seconds,
    )
