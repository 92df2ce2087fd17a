"""Helpers of the core's tests."""

import numpy as np


def random_rigid(rng, translate=1.0):
    """(3, 3) proper rotation as applied to row vectors, and a (3,) translation."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q, rng.normal(size=3) * translate
