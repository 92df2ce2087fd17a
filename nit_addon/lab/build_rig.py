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
from ..prior import polar_rotation
from ..skinning import BODY_SPACE_PATH, FRAMES_PATH, HEADS_PATH, head_weights, rest_frames
from ..template import ASSETS, load_template
from .poses import pose_matrices
from .synth import BodyModel, sample_extreme_identity, sample_identity, sample_wide_identity

RIG_PATH = ASSETS / "rig.npz"
N_COMPONENTS = 32
# the bone heads of a rest body from its own vertices: each head an affine mean (weights summing
# to 1) of the HEAD_SUPPORT vertices nearest it on the mean body, ridge-regularised by HEAD_RIDGE
# (a share of the mean diagonal of the normal matrix). On 200 held-out rest bodies (the build's
# own figures, in the asset's meta): the shape space's heads 1.24 / 4.11 mm off (regular /
# extreme identities), 2,048 vertices at 1e-4 1.01 / 2.42 and 1.25 / 2.50 with 2 mm of noise on
# the vertices; a first try on 800 bodies: 512 vertices at 1e-6, 0.84 / 1.53 but 5.6 / 5.9 noisy
HEAD_SUPPORT = 2048
HEAD_RIDGE = 1e-4
# for a rest body read by the network (the rig route's source at rest), whose vertices carry its
# errors: the route alone on 60 validation triplets 9.20 mm with the shape space's heads, 8.49 /
# 8.27 / 8.16 / 8.20 with ridges of 1e-3 / 3e-3 / 1e-2 / 3e-2
HEAD_RIDGE_ROBUST = 1e-2
# each bone's rest orientation (anny's, the Procrustes rotation of a covariance linear in the
# identity's blendshape coefficients) from a body in the reference pose: the covariance as a free
# linear map of the FRAMES_SUPPORT vertices nearest the bone (its own, then those nearest its head
# and its children's), under a light ridge. A first try from anny's rest bodies (2,048 vertices):
# 1.64 degrees off a bone's turn from its parent with weights summing to zero, 0.48 free at 1e-6;
# from the reference pose at 1e-6, the rig route alone with the true source at rest 2.31 / 4.44 /
# 2.86 / 4.14 mm on 8 triplets of each validation set against 3.08 / 6.65 / 4.58 / 7.51 without
FRAMES_SUPPORT = 2048
FRAMES_RIDGE = 1e-6
# the space of bodies in the reference pose that settles a source's rest
# (``skinning.settled_rest``): principal components of that many anny bodies, on the template's
# first coarser level. On the four validation sets (20 triplets each, the rig route from anny's
# rest alone, mm; a scratch space of 3,000 bodies made the same way, 2026-12-22): 16 / 32 / 64 /
# 128 components 6.80 / 6.44 / 6.52 / 6.64 after one settling step, and 24 / 32 / 48 components
# 6.11 / 6.07 / 6.17 after five (the source as read: 7.13); at full resolution 64 and 128 did no
# better (6.43, 6.51) at 14 MB and more
BODY_SPACE_BODIES = 3000
BODY_SPACE_COMPONENTS = 32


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


def frames_identities(bm: BodyModel, n_regular: int, n_extreme: int, n_wide: int, seed: int):
    """The identities the rest-orientation regressor is fitted and checked on."""
    rng = np.random.default_rng(seed)
    ids = [sample_identity(rng, bm.lc_labels, extreme_rate=0.35) for _ in range(n_regular)]
    ids += [sample_extreme_identity(rng, bm.lc_labels) for _ in range(n_extreme)]
    return ids + [sample_wide_identity(rng, bm.lc_labels) for _ in range(n_wide)]


def reference_bodies(bm: BodyModel, ids: list):
    """((N, V, 3) the identities' bodies in anny's reference pose, the root head at the origin, as
    the datasets store a body at rest; (N, B, 3) their bone heads; (N, B, 3, 3) each bone's
    orientation covariance, whose Procrustes rotation is its rest orientation; (N, V, 3) their
    bodies at anny's rest, the root head at the origin)."""
    m = bm.model
    verts, heads, cov, rests = [], [], [], []
    with torch.no_grad():
        for s in range(0, len(ids), 64):
            b = ids[s : s + 64]
            ph, lc = bm._params(b)
            pose = pose_matrices(
                [{}] * len(b), list(m.bone_labels), m.reference_bone_orientations.numpy()
            )
            pose_t, ph_t, lc_t, fa_t = m.get_tensor_inputs(pose, ph, lc, None)
            coeffs = m._get_phenotype_blendshape_coefficients(ph_t, lc_t, fa_t)
            rest = m.get_rest_model(coeffs)
            transforms, poses = m.get_bone_transforms(pose_t, rest["rest_bone_poses"])
            ref = m.get_skinned_vertices(rest["rest_vertices"], bone_transforms=transforms)
            root = poses[:, :1, :3, 3]
            verts.append((ref - root).double().numpy())
            rests.append((rest["rest_vertices"] - rest["rest_bone_heads"][:, :1]).double().numpy())
            heads.append((poses[:, :, :3, 3] - root).double().numpy())
            blend = torch.einsum(
                "na,akij->nkij", coeffs.double(), m.bone_orientation_blendshapes.double()
            )
            cov.append((m.bone_template_orientation_matrices.double() + blend).numpy())
    return tuple(np.concatenate(x) for x in (verts, heads, cov, rests))


def fit_frames_regressor(verts, heads, cov, parents, weights, support=FRAMES_SUPPORT):
    """(indices (B, support) int32, weights (B, support, 3) float32): each bone's orientation
    covariance (``cov`` (N, B, 3, 3)) of (N, V, 3) bodies as a linear map of its support vertices
    (``skinning.rest_frames``), by ridge regression (FRAMES_RIDGE)."""
    mean_body, mean_heads = verts.mean(0), heads.mean(0)
    idx, wts = [], []
    for b in range(heads.shape[1]):
        near = [mean_heads[b]] + [mean_heads[k] for k in np.flatnonzero(parents == b)]
        d = np.min([np.linalg.norm(mean_body - p, axis=1) for p in near], axis=0)
        d = np.where(weights[:, b] > 0, 0.0, d)  # the bone's own vertices first
        sup = np.sort(np.argsort(d, kind="stable")[:support])
        x = verts[:, sup, :].transpose(0, 2, 1).reshape(-1, support)  # rows: (body, axis)
        xtx = x.T @ x
        lam = FRAMES_RIDGE * np.trace(xtx) / support
        idx.append(sup)
        wts.append(np.linalg.solve(xtx + lam * np.eye(support), x.T @ cov[:, b].reshape(-1, 3)))
    return np.asarray(idx, dtype=np.int32), np.asarray(wts, dtype=np.float32)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c = (np.trace(np.swapaxes(a, -1, -2) @ b, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def build_rest_frames(out: Path = FRAMES_PATH) -> dict:
    """Fit and save the rest-orientation regressor (``fit_frames_regressor``) and anny's reference
    bone orientations; returns its held-out errors (degrees, each bone's turn from its parent,
    weighted by the bone's skinning mass)."""
    from .. import fitting

    t0 = time.time()
    bm = BodyModel()
    rig = fitting.load_rig()
    parents, weights = np.asarray(rig.parents), rig.weights.double().numpy()
    verts, heads, cov, _ = reference_bodies(bm, frames_identities(bm, 700, 150, 150, seed=0))
    idx, wts = fit_frames_regressor(verts, heads, cov, parents, weights)
    del verts
    tv, _, tc, _ = reference_bodies(bm, frames_identities(bm, 120, 40, 40, seed=1))
    reference = bm.model.reference_bone_orientations.double().numpy()
    arrays = {"indices": idx.astype(np.int16), "weights": wts, "reference": reference}
    true = polar_rotation(tc)
    mass = weights.sum(0)[1:]

    def err(bodies):
        got = np.stack([rest_frames(b, arrays) for b in bodies])
        rel = _angle_deg(
            got[:, 1:] @ np.swapaxes(got[:, :-1], -1, -2),
            true[:, 1:] @ np.swapaxes(true[:, :-1], -1, -2),
        )
        e = (rel * mass).sum(1) / mass.sum()
        return [round(float(e[:120].mean()), 3), round(float(e[120:].mean()), 3)]

    noisy = tv + np.random.default_rng(0).normal(size=tv.shape) * 0.001
    stats = {
        "support": FRAMES_SUPPORT,
        "ridge": FRAMES_RIDGE,
        "heldout_deg_regular_extreme_or_wide": err(tv),
        "heldout_noisy_1mm_deg_regular_extreme_or_wide": err(noisy),
    }
    meta = {"anny_version": bm.anny_version, "stats": stats}
    with atomic_path(out) as tmp:
        np.savez_compressed(
            tmp, **arrays, meta_json=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        )
    stats["seconds"] = round(time.time() - t0, 1)
    return stats


def fit_head_regressor(verts, heads, support: int = HEAD_SUPPORT, ridge: float = HEAD_RIDGE):
    """(indices (B, support) int32, weights (B, support) float32): each bone head of (N, V, 3)
    rest bodies as the weighted sum of its support vertices (weights summing to 1, so it moves
    with the body; least squares over the samples, ridge towards the plain mean)."""
    mean_body, mean_heads = verts.mean(0), heads.mean(0)
    idx, wts = [], []
    for b in range(heads.shape[1]):
        sup = np.sort(np.argsort(np.linalg.norm(mean_body - mean_heads[b], axis=1))[:support])
        x = verts[:, sup, :].transpose(0, 2, 1).reshape(-1, support)  # rows: (body, axis)
        y = heads[:, b, :].reshape(-1)
        xtx = x.T @ x
        lam = ridge * np.trace(xtx) / support
        # minimise |X w - y|^2 + lam |w - uniform|^2 subject to sum(w) = 1 (KKT system)
        kkt = np.zeros((support + 1, support + 1))
        kkt[:support, :support] = xtx + lam * np.eye(support)
        kkt[:support, support] = kkt[support, :support] = 1.0
        rhs = np.concatenate([x.T @ y + lam / support, [1.0]])
        idx.append(sup)
        wts.append(np.linalg.solve(kkt, rhs)[:support])
    return np.asarray(idx, dtype=np.int32), np.asarray(wts, dtype=np.float32)


def build_head_regressor(out: Path = HEADS_PATH) -> dict:
    """Fit and save the head regressor (``fit_head_regressor``) on the rig's own sample of rest
    bodies; returns its held-out errors beside the shape space's."""
    t0 = time.time()
    bm = BodyModel()
    verts, heads = rest_bodies(bm, 1200, 200, seed=0)
    # stored in float16 (the heads move by 0.008 mm on average, 0.08 at most; the loader puts each
    # row's sum back to 1), half the size in the extension's zip
    idx, wts = fit_head_regressor(verts, heads)
    idx_r, wts_r = fit_head_regressor(verts, heads, ridge=HEAD_RIDGE_ROBUST)
    wts, wts_r = head_weights(wts.astype(np.float16)), head_weights(wts_r.astype(np.float16))
    assert (idx == idx_r).all()  # the support depends on the mean body alone
    tv, th = rest_bodies(bm, 160, 40, seed=1)
    del verts
    noisy = tv + np.random.default_rng(0).normal(size=tv.shape) * 0.002

    def read(w, bodies):
        return np.einsum("bk,nbki->nbi", w.astype(np.float64), bodies[:, idx])

    with np.load(RIG_PATH) as z:
        basis = z["basis"].astype(np.float64).reshape(len(z["basis"]), -1)
        mean, hm, hb = z["mean"].astype(np.float64), z["heads_mean"], z["heads_basis"]
    coef = (tv - mean).reshape(len(tv), -1) @ np.linalg.pinv(basis)
    spaced = hm + np.einsum("nk,kbi->nbi", coef, hb.astype(np.float64))

    def err(h):
        e = 1000 * np.linalg.norm(h - th, axis=-1)
        return [round(float(e[:160].mean()), 2), round(float(e[160:].mean()), 2)]

    stats = {
        "support": HEAD_SUPPORT,
        "ridge": HEAD_RIDGE,
        "ridge_robust": HEAD_RIDGE_ROBUST,
        "heldout_mm_regular_extreme": err(read(wts, tv)),
        "heldout_noisy_2mm_mm_regular_extreme": err(read(wts, noisy)),
        "robust_heldout_mm_regular_extreme": err(read(wts_r, tv)),
        "robust_heldout_noisy_2mm_mm_regular_extreme": err(read(wts_r, noisy)),
        "shape_space_heldout_mm_regular_extreme": err(spaced),
    }
    meta = {"anny_version": bm.anny_version, "stats": stats}
    with atomic_path(out) as tmp:
        np.savez_compressed(
            tmp,
            indices=idx.astype(np.int16),
            weights=wts.astype(np.float16),
            weights_robust=wts_r.astype(np.float16),
            meta_json=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        )
    stats["seconds"] = round(time.time() - t0, 1)
    return stats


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


def build_body_space(
    out: Path = BODY_SPACE_PATH, n: int = BODY_SPACE_BODIES, k: int = BODY_SPACE_COMPONENTS
) -> dict:
    """Fit and save the space of bodies in the reference pose (``skinning.settled_rest``): the
    mean and the first ``k`` principal components of ``n`` anny bodies there (regular, extreme
    and wide identities; the datasets' rest, the root head at the origin), on the vertices the
    template keeps at its first coarser level. Returns how well it holds bodies it was not built
    from (mean mm from their nearest body of the space)."""
    t0 = time.time()
    bm = BodyModel()
    kept = np.asarray(load_template().arrays["kept_1"], dtype=np.int64)

    def coarse(ids):
        return np.concatenate(
            [reference_bodies(bm, ids[s : s + 256])[0][:, kept] for s in range(0, len(ids), 256)]
        )

    x = coarse(frames_identities(bm, n * 6 // 10, n // 10, n - n * 7 // 10, seed=2))
    mean = x.mean(0)
    _, s, vt = np.linalg.svd((x - mean).reshape(len(x), -1), full_matrices=False)
    scale = s[:k] / np.sqrt(len(x))  # each component's standard deviation, metres
    held = coarse(frames_identities(bm, 120, 40, 40, seed=3)) - mean
    flat = held.reshape(len(held), -1)
    res = np.linalg.norm((flat - (flat @ vt[:k].T) @ vt[:k]).reshape(held.shape), axis=2)
    stats = {
        "bodies": len(x),
        "components": k,
        "vertices": len(kept),
        "variance_kept": round(float((s[:k] ** 2).sum() / (s**2).sum()), 6),
        "heldout_mm_regular_extreme_or_wide": [
            round(float(1000 * res[:120].mean()), 3),
            round(float(1000 * res[120:].mean()), 3),
        ],
    }
    meta = {"anny_version": bm.anny_version, "stats": stats}
    with atomic_path(out) as tmp:
        np.savez_compressed(
            tmp,
            mean=mean.astype(np.float32),
            basis=(vt[:k].reshape(k, -1, 3) * scale[:, None, None]).astype(np.float16),
            meta_json=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        )
    stats["seconds"] = round(time.time() - t0, 1)
    return stats


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=RIG_PATH)
    p.add_argument("--components", type=int, default=N_COMPONENTS)
    p.add_argument(
        "--heads-only",
        action="store_true",
        help="rebuild only the bone-head regressor (assets/head_regressor.npz)",
    )
    p.add_argument(
        "--frames-only",
        action="store_true",
        help="rebuild only the rest-orientation regressor (assets/rest_frames.npz)",
    )
    p.add_argument(
        "--body-space-only",
        action="store_true",
        help="rebuild only the space of bodies in the reference pose (assets/body_space.npz)",
    )
    a = p.parse_args(argv)
    if a.body_space_only:
        print(json.dumps(build_body_space(), indent=1))
        return
    if not (a.heads_only or a.frames_only):
        print(json.dumps(build(a.out, a.components), indent=1))
    if not a.frames_only:
        print(json.dumps(build_head_regressor(), indent=1))
    print(json.dumps(build_rest_frames(), indent=1))
    print(json.dumps(build_body_space(), indent=1))


if __name__ == "__main__":
    main()
