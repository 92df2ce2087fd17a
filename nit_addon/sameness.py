"""Whether a pose source is the identity's own body, in another pose: then its result is the source
itself (issue 15: a character retargeted onto itself gives its animation back; the network alone
brought it back 5 mm off).

Posing moves a body's surface almost rigidly, so its edges keep their lengths; another body's
differ. The median relative difference of edge lengths between the two, over a fixed sample of
the template's body edges, was exactly 0 for every ExtAnny body against itself in another pose (25
cases) and at least 0.024 between two bodies (800 cases of the test and validation sets; 0.13 on
average). numpy only; about 0.3 ms a frame.
"""

from __future__ import annotations

from functools import cache
from typing import TYPE_CHECKING

import numpy as np

from .placement import fade
from .surface import unique_edges
from .template import load_template

if TYPE_CHECKING:
    from .validate import Body

N_EDGES = 4000  # body edges sampled (a fixed sample: every call measures the same ones)
# the median relative edge-length difference up to which the source counts as the identity's own
# body (the result is the source), and from which it is another's (the network's result); between
# them the two are blended
SAME, OTHER = 0.003, 0.01


@cache
def _edges() -> np.ndarray:
    t = load_template()
    faces = t.faces[np.all(t.components[t.faces] == 0, axis=1)]
    e = unique_edges(faces)
    keep = np.random.default_rng(0).choice(len(e), size=min(N_EDGES, len(e)), replace=False)
    return e[np.sort(keep)]


def _lengths(verts: np.ndarray) -> np.ndarray:
    e = _edges()
    v = np.asarray(verts, dtype=np.float64)
    return np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)


class SameBody:
    """The identity's edge lengths, kept for the frames of a clip; ``weight`` of a pose source:
    1 for the identity's own body, 0 for another's."""

    def __init__(self, identity: np.ndarray):
        self.lengths = np.maximum(_lengths(identity), 1e-12)

    def difference(self, source: np.ndarray) -> float:
        """The median relative difference of the source's edge lengths from the identity's."""
        return float(np.median(np.abs(_lengths(source) / self.lengths - 1.0)))

    def weight(self, source: np.ndarray) -> float:
        return float(fade(self.difference(source), (SAME, OTHER)))

    def blend(self, result: np.ndarray, source: Body) -> np.ndarray:
        """The result (V, 3) world space, or the source itself (its vertices where it stands)
        where it is the identity's own body, or a blend of the two near that."""
        w = self.weight(source.vertices)
        if w == 0.0:
            return result
        own = source.vertices.astype(np.float64) + source.origin
        return w * own + (1.0 - w) * np.asarray(result, dtype=np.float64)
