"""Build the shipped fitting rig from anny (run once; needs the `train` extra).

    python -m nit_addon.lab.build_rig [--out nit_addon/assets/rig.npz]

The rig is what registration (``nit_addon.registration``) fits onto a user's mesh without anny: a
linear shape space of anny's rest bodies (mean and principal components, from random regular and
extreme identities), the rest bone heads as a linear function of the same coefficients, anny's
skinning weights and its bone tree. Posing is linear blend skinning about the bone heads with
rotations in world axes at the rest pose, carried down the chain (anny's 'local-ref' pose).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from ..files import atomic_path
from ..template import ASSETS
from .synth import BodyModel, sample_extreme_identity, sample_identity

RIG_PATH = ASSETS / "rig.npz"
N_COMPONENTS = 32


def rest_bodies(bm: BodyModel, n_regular: int, n_extreme: int, seed: int):
    """(N, V, 3) rest vertices and (N, B, 3) rest bone heads, the root head at the origin."""
    rng = np.random.default_rng(seed)
    ids = [sample_identity(rng, bm.lc_labels, extreme_rate=0.35) for _ in range(n_regular)]
    ids += [sample_extreme_identity(rng, bm.lc_labels) for _ in range(n_extreme)]
    m = bm.model
    verts, heads = [], []
    with torch.no_grad():
        for s in range(0, len(ids), 64):
            b = ids[s : s + 64]
            ph, lc = bm._params(b)
            pose = torch.eye(4).repeat(len(b), len(m.bone_labels), 1, 1)
            _, ph_t, lc_t, fa_t = m.get_tensor_inputs(pose, ph, lc, None)
            rest = m.get_rest_model(m._get_phenotype_blendshape_coefficients(ph_t, lc_t, fa_t))
            root = rest["rest_bone_heads"][:, :1]
            verts.append((rest["rest_vertices"] - root).numpy())
            heads.append((rest["rest_bone_heads"] - root).numpy())
    return np.concatenate(verts).astype(np.float64), np.concatenate(heads).astype(np.float64)


def build(out: Path, n_components: int = N_COMPONENTS) -> dict:
    t0 = time.time()
    bm = BodyModel()
    m = bm.model
    verts, heads = rest_bodies(bm, 1200, 200, seed=0)
    n, v = len(verts), verts.shape[1]
    mean = verts.mean(0)
    x = (verts - mean).reshape(n, -1)
    _, s, vt = np.linalg.svd(x, full_matrices=False)
    basis = vt[:n_components]  # (K, 3V), orthonormal
    coeff = x @ basis.T  # (N, K)
    scale = s[:n_components] / np.sqrt(n)  # each component's standard deviation, metres
    # the bone heads, linear in the same coefficients (least squares over the samples)
    h = (heads - heads.mean(0)).reshape(n, -1)
    heads_basis, *_ = np.linalg.lstsq(coeff, h, rcond=None)
    head_res = np.abs(h - coeff @ heads_basis).reshape(n, -1, 3)
    # how well K components hold identities they were not built from
    tv, th = rest_bodies(bm, 160, 40, seed=1)
    tx = (tv - mean).reshape(len(tv), -1)
    for k in (8, 16, 24, 32, 48, 64):
        r = np.linalg.norm((tx - (tx @ vt[:k].T) @ vt[:k]).reshape(len(tv), v, 3), axis=2)
        print(f"{k} components: held-out vertex error {1000 * r.mean():.2f} mm mean")
    recon = (tx @ basis.T) @ basis
    err = np.linalg.norm((tx - recon).reshape(len(tv), v, 3), axis=2)
    stats = {
        "samples": n,
        "components": n_components,
        "variance_kept": float((s[:n_components] ** 2).sum() / (s**2).sum()),
        "holdout_vertex_error_mm_mean": float(1000 * err.mean()),
        "holdout_vertex_error_mm_p99": float(1000 * np.percentile(err, 99)),
        "head_fit_error_mm_mean": float(1000 * np.linalg.norm(head_res, axis=2).mean()),
    }
    meta = {
        "bone_labels": list(m.bone_labels),
        "anny_version": bm.anny_version,
        "stats": stats,
    }
    with atomic_path(out) as tmp:
        np.savez_compressed(
            tmp,
            mean=mean.astype(np.float32),
            basis=(basis.reshape(n_components, v, 3) * scale[:, None, None]).astype(np.float16),
            heads_mean=heads.mean(0).astype(np.float32),
            heads_basis=(heads_basis.reshape(n_components, -1, 3) * scale[:, None, None]).astype(
                np.float32
            ),
            parents=np.asarray(m.bone_parents, dtype=np.int16),
            skin_indices=m.vertex_bone_indices.numpy().astype(np.int16),
            skin_weights=m.vertex_bone_weights.numpy().astype(np.float32),
            meta_json=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        )
    stats["seconds"] = time.time() - t0
    return stats


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=RIG_PATH)
    p.add_argument("--components", type=int, default=N_COMPONENTS)
    a = p.parse_args(argv)
    print(json.dumps(build(a.out, a.components), indent=1))


if __name__ == "__main__":
    main()
