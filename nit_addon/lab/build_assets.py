"""Build the shipped template assets from the anny body model (run once; needs the `train` extra).

    python -m nit_addon.lab.build_assets [--out nit_addon/assets/template.npz]

Writes one npz with the full-resolution template (anny's default topology, in anny's vertex order),
the neutral rest body, the CoMA mesh hierarchy with its sampling matrices and spirals, the body-part
labels for the rigidity loss and the map from the MakeHuman base mesh. Runtime code only loads it
(`nit_addon.template`), so inference never needs anny.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ..files import atomic_path
from ..geometry import connected_components
from . import hierarchy

# Level sizes: level 1 is the paper's working resolution (section 3.4 decimates FAUST's 6,890
# vertices to 2,297), so the losses cost what they cost in the paper; below it each level divides by
# 4 as in CoMA and SpiralNet++. 36 vertices is the smallest level that still gives every one of the
# 4 connected pieces (body, mouth, two eyes) a closed shape.
LEVEL_SIZES = (13718, 2297, 575, 144, 36)
SPIRAL_LENGTH = 9  # SpiralNet++ default: the vertex, its 1-ring and the start of its 2-ring

# Dominant skinning bone -> body part. Finger, toe and eye bones fold into hands, feet and head.
PART_OF_BONE_PREFIX = [
    ("head", "head"),
    ("eye", "head"),
    ("neck", "neck"),
    ("spine01", "chest"),
    ("spine02", "chest"),
    ("spine03", "belly"),
    ("spine04", "belly"),
    ("spine05", "hips"),
    ("root", "hips"),
    ("pelvis", "hips"),
    ("clavicle", "chest"),
    ("shoulder01", "chest"),  # alone they dominate only 16 vertices a side
    ("upperarm", "upperarm"),
    ("lowerarm", "forearm"),
    ("wrist", "hand"),
    ("finger", "hand"),
    ("metacarpal", "hand"),
    ("upperleg", "thigh"),
    ("lowerleg", "shin"),
    ("foot", "foot"),
    ("toe", "foot"),
]


MIDLINE_PARTS = ("head", "neck", "chest", "belly", "hips")


def part_of_bone(bone: str) -> str:
    for prefix, part in PART_OF_BONE_PREFIX:
        if bone.startswith(prefix):
            side = bone[-1] if bone.endswith((".L", ".R")) and part not in MIDLINE_PARTS else ""
            return f"{part}.{side}" if side else part
    raise KeyError(f"no body part for bone {bone!r}")


def fit_pelvis_regressor(model, part_labels, part_names, n_bodies: int = 384, seed: int = 0):
    """Affine weights w over the hip, belly and thigh vertices (sum 1) such that w @ vertices is the
    pelvis joint (anny's root bone head) of any body in any pose: ridge-regularised least squares on
    random anny bodies. Being affine and linear, it moves with any rigid motion of the body."""
    from . import poses as P
    from . import synth

    rng = np.random.default_rng(seed)
    body = synth.BodyModel()
    ids = [synth.sample_identity(rng, body.lc_labels) for _ in range(n_bodies)]
    pose_list = [
        P.random_pose(rng) if k % 2 else P.family_pose(P.FAMILIES[k % len(P.FAMILIES)], rng)
        for k in range(n_bodies)
    ]
    # pelvis at the origin: the target is 0
    verts = body.generate(ids, pose_list).astype(np.float64)
    support = np.flatnonzero(
        np.isin(part_labels, [part_names.index(p) for p in ("hips", "belly", "thigh.L", "thigh.R")])
    )
    x = verts[:, support, :].transpose(0, 2, 1).reshape(-1, len(support))  # rows: (body, axis)
    lam = 1e-6 * np.trace(x.T @ x) / len(support)
    # minimise |X w|² + lam |w - uniform|² subject to sum(w) = 1 (KKT system)
    n = len(support)
    kkt = np.zeros((n + 1, n + 1))
    kkt[:n, :n] = x.T @ x + lam * np.eye(n)
    kkt[:n, n] = kkt[n, :n] = 1.0
    rhs = np.concatenate([lam * np.full(n, 1.0 / n), [1.0]])
    w_s = np.linalg.solve(kkt, rhs)[:n]
    w = np.zeros(len(part_labels))
    w[support] = w_s
    resid = np.linalg.norm((verts * w[None, :, None]).sum(1), axis=1) * 1000
    hips_resid = (
        np.linalg.norm(verts[:, part_labels == part_names.index("hips")].mean(1), axis=1) * 1000
    )
    fit = {
        "bodies": n_bodies,
        "support_vertices": int(n),
        "residual_mm_mean": round(float(resid.mean()), 2),
        "residual_mm_max": round(float(resid.max()), 2),
        "hips_centroid_offset_mm_mean": round(float(hips_resid.mean()), 2),
    }
    return w.astype(np.float32), fit


def build(out: Path) -> dict:
    import anny
    import torch

    t0 = time.time()
    model = anny.Anny()
    with torch.no_grad():
        rest = model()  # all phenotypes 0.5, no local changes, reference A-pose
    root = rest["rest_bone_heads"][0, 0].double().numpy()
    neutral = rest["vertices"][0].double().numpy() - root
    faces = model.faces.numpy().astype(np.int64)
    n = len(neutral)
    assert (n, len(faces)) == (13718, 27420), (n, len(faces))
    comp = connected_components(faces, n)

    weights = model.vertex_bone_weights.numpy()
    indices = model.vertex_bone_indices.numpy()
    dominant = indices[np.arange(n), weights.argmax(axis=1)]
    bone_part = [part_of_bone(b) for b in model.bone_labels]
    part_names = sorted(set(bone_part))
    part_labels = np.array([part_names.index(bone_part[b]) for b in dominant], dtype=np.int16)

    arrays: dict[str, np.ndarray] = {
        "neutral_vertices": neutral.astype(np.float32),
        "faces": faces.astype(np.int32),
        "components": comp.astype(np.int8),
        "part_labels": part_labels,
        "base_mesh_vertex_indices": model.base_mesh_vertex_indices.numpy().astype(np.int32),
        "mirror": mirror_map(neutral, faces).astype(np.int32),
    }
    level_verts, level_faces, level_comp = neutral, faces, comp
    arrays["spirals_0"] = hierarchy.spiral_indices(level_verts, level_faces, SPIRAL_LENGTH).astype(
        np.int32
    )
    levels = [{"vertices": n, "faces": len(faces)}]
    for lvl, size in enumerate(LEVEL_SIZES[1:], start=1):
        kept, cfaces = hierarchy.qem_decimate(level_verts, level_faces, size)
        up = hierarchy.up_matrix(level_verts, level_comp, kept, cfaces).tocoo()
        coarse = level_verts[kept]
        arrays[f"kept_{lvl}"] = kept.astype(np.int32)
        arrays[f"faces_{lvl}"] = cfaces.astype(np.int32)
        arrays[f"spirals_{lvl}"] = hierarchy.spiral_indices(coarse, cfaces, SPIRAL_LENGTH).astype(
            np.int32
        )
        arrays[f"up_{lvl}_rows"] = up.row.astype(np.int32)
        arrays[f"up_{lvl}_cols"] = up.col.astype(np.int32)
        arrays[f"up_{lvl}_vals"] = up.data.astype(np.float32)
        upsample_err = np.linalg.norm(up.tocsr() @ coarse - level_verts, axis=1) * 1000
        levels.append(
            {
                "vertices": len(kept),
                "faces": len(cfaces),
                "pieces": np.bincount(level_comp[kept]).tolist(),
                "upsample_error_mm_mean": round(float(upsample_err.mean()), 3),
                "upsample_error_mm_max": round(float(upsample_err.max()), 3),
            }
        )
        level_verts, level_faces, level_comp = coarse, cfaces, level_comp[kept]

    meta = {
        "source": f"anny {anny.__version__}, rig 'anny', topology 'anny' (MakeHuman, CC0 assets)",
        "units": "metres",
        "axes": "Z up, body faces -Y, +X is the body's left; origin at the pelvis (root bone head)",
        "neutral": "all six phenotypes 0.5, no local changes, reference A-pose",
        "base_mesh_vertex_count": 19158,
        "spiral_length": SPIRAL_LENGTH,
        "levels": levels,
        "part_names": part_names,
        "part_vertex_counts": np.bincount(part_labels, minlength=len(part_names)).tolist(),
        "piece_vertex_counts": np.bincount(comp).tolist(),
        "build_seconds": round(time.time() - t0, 1),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    _save(out, arrays, meta)
    # the regressor is fitted on bodies that the synthesis code makes with the template just written
    from ..template import load_template

    load_template.cache_clear()
    arrays["pelvis_weights"], meta["pelvis_regressor"] = fit_pelvis_regressor(
        model, part_labels, part_names
    )
    meta["build_seconds"] = round(time.time() - t0, 1)
    _save(out, arrays, meta)
    load_template.cache_clear()
    return meta


def mirror_map(neutral: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The left-right vertex permutation of the template: vertex i's mirror image (x -> -x) is
    vertex [i]. Nearest neighbours on the neutral body (MakeHuman's mesh is symmetric to 0.4 mm),
    with the few ties of its slightly asymmetric vertices settled by an optimal assignment. Checked:
    an involution that maps every triangle onto a triangle."""
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial import cKDTree

    v = np.asarray(neutral, dtype=np.float64)
    flipped = v * [-1.0, 1.0, 1.0]
    _, perm = cKDTree(v).query(flipped)
    hit, count = np.unique(perm, return_counts=True)
    clash = np.flatnonzero(np.isin(perm, hit[count > 1]))
    free = np.concatenate([hit[count > 1], np.setdiff1d(np.arange(len(v)), hit)])
    rows, cols = linear_sum_assignment(
        np.linalg.norm(flipped[clash][:, None] - v[free][None], axis=-1)
    )
    perm[clash[rows]] = free[cols]
    if not (perm[perm] == np.arange(len(v))).all():
        raise RuntimeError("the template's mirror map is not an involution")
    known = set(map(tuple, np.sort(faces, axis=1).tolist()))
    if not all(tuple(f) in known for f in np.sort(perm[faces], axis=1).tolist()):
        raise RuntimeError("the template's mirror map does not map triangles onto triangles")
    return perm


def add_mirror(path: Path) -> None:
    """Add the mirror map to an already built template file (no anny needed)."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop("meta_json").tobytes().decode())
    arrays["mirror"] = mirror_map(
        arrays["neutral_vertices"], arrays["faces"].astype(np.int64)
    ).astype(np.int32)
    _save(path, arrays, meta)


def _save(out: Path, arrays: dict, meta: dict) -> None:
    arrays = dict(arrays, meta_json=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
    with atomic_path(out, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrays)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "assets" / "template.npz")
    meta = build(ap.parse_args().out)
    print(json.dumps(meta, indent=1))


if __name__ == "__main__":
    main()
