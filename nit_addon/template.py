"""The shipped template: topology, neutral body, mesh hierarchy and body parts, loaded from
``assets/template.npz`` (built by ``python -m nit_addon.lab.build_assets``). Loading needs numpy
only (the hierarchy, built on first use, needs scipy), never anny.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cache, cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .defaults import N_BASE_MESH_VERTICES, N_TEMPLATE_VERTICES

if TYPE_CHECKING:
    import scipy.sparse as sp

ASSETS = Path(__file__).parent / "assets"
TEMPLATE_PATH = ASSETS / "template.npz"
N_VERTICES = N_TEMPLATE_VERTICES
N_FACES = 27420
__all__ = [
    "N_BASE_MESH_VERTICES",
    "N_FACES",
    "N_VERTICES",
    "AssetError",
    "Level",
    "Template",
    "load_template",
    "read_asset",
]

# what rebuilds each shipped .npz asset (they are committed, so normally nothing does)
_BUILDS = {
    "template.npz": "python -m nit_addon.lab.build_assets",
    "rig.npz": "python -m nit_addon.lab.build_rig",
    "head_regressor.npz": "python -m nit_addon.lab.build_rig --heads-only",
    "rest_frames.npz": "python -m nit_addon.lab.build_rig --frames-only",
    "body_space.npz": "python -m nit_addon.lab.build_rig --body-space-only",
    "samples.npz": "python -m nit_addon.lab.samples",
    "turn_corrector.npz": "python -m nit_addon.lab.build_corrector data/extanny-corr "
    "data/extanny-corr2 data/extanny-corr3",
}


class AssetError(ValueError):
    """A shipped asset that is missing, damaged or of another version: the install is incomplete."""


class _Asset(dict):
    """An asset's arrays by name; a name it lacks raises AssetError, not KeyError."""

    def __init__(self, arrays: dict, path: Path, mend: str):
        super().__init__(arrays)
        self._path, self._mend = path, mend

    def __missing__(self, key):
        raise AssetError(
            f"NIT's asset {self._path} is not the one this version reads (it lacks {key}); "
            f"{self._mend}"
        )


def read_asset(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of an .npz asset, read whole (so a damaged file fails here, on its checksums,
    and not halfway through a transfer) and never unpickled. Raises AssetError that names the file,
    what is wrong with it (missing, unreadable, or, when a name is asked of it, without that
    array) and what mends it."""
    path = Path(path)
    mend = "reinstall NIT"
    if path.name in _BUILDS:
        mend += f", or rebuild it with `{_BUILDS[path.name]}` (needs `pip install .[train]`)"
    if not path.is_file():
        raise AssetError(f"NIT's asset {path.name} is missing (no file at {path}); {mend}")
    try:
        with np.load(path, allow_pickle=False) as z:
            a = _Asset({k: z[k] for k in z.files}, path, mend)
    except Exception as e:  # a damaged zip raises from zipfile, zlib or numpy's format reader
        raise AssetError(f"NIT's asset {path} is damaged and cannot be read ({e}); {mend}") from e
    return a


@dataclass(frozen=True)
class Level:
    """One resolution of the hierarchy. Level 0 is the full template."""

    vertices: np.ndarray  # (V_l, 3) float32, the neutral body at this resolution, metres
    faces: np.ndarray  # (F_l, 3) int64
    spirals: np.ndarray  # (V_l, S) int64 spiral neighbourhoods
    down: sp.csr_matrix | None  # (V_l, V_{l-1}) selection from the finer level; None at level 0
    up: sp.csr_matrix | None  # (V_{l-1}, V_l) barycentric up-sampling to the finer level
    parts: np.ndarray  # (V_l,) int body-part label


@dataclass(frozen=True)
class Template:
    neutral: np.ndarray  # (13718, 3) float32: all phenotypes 0.5, A-pose, metres, Z up, facing -Y
    faces: np.ndarray  # (27420, 3) int64, anny's vertex order
    components: np.ndarray  # (13718,) int: 0 body, 1 mouth, 2 and 3 the eyes
    part_labels: np.ndarray  # (13718,) int index into part_names
    part_names: tuple[str, ...]
    base_mesh_vertex_indices: np.ndarray  # (13718,) int: template vertex i is base-mesh vertex [i]
    # (13718,) affine weights: pelvis_weights @ verts is the pelvis joint
    pelvis_weights: np.ndarray
    mirror: np.ndarray  # (13718,) int: the left-right permutation, vertex i's mirror image is [i]
    meta: dict
    arrays: dict = field(repr=False)  # the raw assets, from which ``levels`` is built on first use

    @cached_property
    def levels(self) -> tuple[Level, ...]:
        """The hierarchy, level 0 the full template (the network needs it; it needs scipy, which the
        rotation prior does not, so that is imported only here)."""
        return _levels(self.arrays, self.meta)

    def pelvis(self, verts: np.ndarray) -> np.ndarray:
        """The pelvis joint (anny's root bone head) of (..., 13718, 3) bodies in any pose: (..., 3).
        An affine regressor fitted on anny bodies (0.4 mm mean residual, build_assets)."""
        return np.einsum("v,...vi->...i", self.pelvis_weights, np.asarray(verts, dtype=np.float64))

    def reflect(self, verts: np.ndarray) -> np.ndarray:
        """(..., 13718, 3) bodies mirrored left-right (x -> -x), still on the template: the left
        hand's vertices hold the mirrored right hand. A mirrored body is a valid body in the
        mirrored pose."""
        v = np.asarray(verts)
        return v[..., self.mirror, :] * np.array([-1.0, 1.0, 1.0], dtype=v.dtype)

    @property
    def n_vertices(self) -> int:
        return len(self.neutral)


@cache
def load_template(path: str | Path = TEMPLATE_PATH) -> Template:
    """Load and cache the template assets. Raises AssetError (a ValueError) that says what is
    wrong with a missing or damaged file and the command that builds it."""
    a = read_asset(path)
    meta = json.loads(a["meta_json"].tobytes().decode())
    neutral = a["neutral_vertices"]
    parts = a["part_labels"].astype(np.int64)
    return Template(
        neutral=neutral,
        faces=a["faces"].astype(np.int64),
        components=a["components"].astype(np.int64),
        part_labels=parts,
        part_names=tuple(meta["part_names"]),
        base_mesh_vertex_indices=a["base_mesh_vertex_indices"].astype(np.int64),
        pelvis_weights=a["pelvis_weights"].astype(np.float64),
        mirror=a["mirror"].astype(np.int64),
        meta=meta,
        arrays=a,
    )


def _levels(a: dict, meta: dict) -> tuple[Level, ...]:
    import scipy.sparse as sp

    parts = a["part_labels"].astype(np.int64)
    levels = [
        Level(
            a["neutral_vertices"],
            a["faces"].astype(np.int64),
            a["spirals_0"].astype(np.int64),
            None,
            None,
            parts,
        )
    ]
    for lvl in range(1, len(meta["levels"])):
        kept = a[f"kept_{lvl}"].astype(np.int64)
        finer = levels[-1]
        n_fine, n = len(finer.vertices), len(kept)
        down = sp.csr_matrix((np.ones(n, np.float32), (np.arange(n), kept)), shape=(n, n_fine))
        up = sp.csr_matrix(
            (a[f"up_{lvl}_vals"], (a[f"up_{lvl}_rows"], a[f"up_{lvl}_cols"])), shape=(n_fine, n)
        )
        levels.append(
            Level(
                finer.vertices[kept],
                a[f"faces_{lvl}"].astype(np.int64),
                a[f"spirals_{lvl}"].astype(np.int64),
                down,
                up,
                finer.parts[kept],
            )
        )
    return tuple(levels)
