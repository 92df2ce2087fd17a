"""Build the shipped template assets from the anny body model (run once; needs the `train` extra).

    python -m nit_addon.build_assets [--out nit_addon/assets/template.npz]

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

from . import hierarchy
from .geometry import connected_components

# Level sizes: level 1 is the paper's working resolution (section 3.4 decimates FAUST's 6,890 vertices
# to 2,297), so the losses cost what they cost in the paper; below it each level divides by 4 as in
# CoMA and SpiralNet++. 36 vertices is the smallest level that still gives every one of the 4
# connected pieces (body, mouth, two eyes) a closed shape.
LEVEL_SIZES = (13718, 2297, 575, 144, 36)
SPIRAL_LENGTH = 9  # SpiralNet++ default: the vertex, its 1-ring and the start of its 2-ring

# Dominant skinning bone -> body part. Finger, toe and eye bones fold into hands, feet and head.
PART_OF_BONE_PREFIX = [
    ("head", "head"), ("eye", "head"), ("neck", "neck"),
    ("spine01", "chest"), ("spine02", "chest"), ("spine03", "belly"), ("spine04", "belly"),
    ("spine05", "hips"), ("root", "hips"), ("pelvis", "hips"),
    ("clavicle", "chest"), ("shoulder01", "chest"),  # alone they dominate only 16 vertices a side
    ("upperarm", "upperarm"), ("lowerarm", "forearm"),
    ("wrist", "hand"), ("finger", "hand"), ("metacarpal", "hand"),
    ("upperleg", "thigh"), ("lowerleg", "shin"), ("foot", "foot"), ("toe", "foot"),
]  # fmt: skip


MIDLINE_PARTS = ("head", "neck", "chest", "belly", "hips")


def part_of_bone(bone: str) -> str:
    for prefix, part in PART_OF_BONE_PREFIX:
        if bone.startswith(prefix):
            side = bone[-1] if bone.endswith((".L", ".R")) and part not in MIDLINE_PARTS else ""
            return f"{part}.{side}" if side else part
    raise KeyError(f"no body part for bone {bone!r}")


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
    }
    level_verts, level_faces, level_comp = neutral, faces, comp
    arrays["spirals_0"] = hierarchy.spiral_indices(level_verts, level_faces, SPIRAL_LENGTH).astype(np.int32)
    levels = [{"vertices": n, "faces": len(faces)}]
    for lvl, size in enumerate(LEVEL_SIZES[1:], start=1):
        kept, cfaces = hierarchy.qem_decimate(level_verts, level_faces, size)
        up = hierarchy.up_matrix(level_verts, level_comp, kept, cfaces).tocoo()
        coarse = level_verts[kept]
        arrays[f"kept_{lvl}"] = kept.astype(np.int32)
        arrays[f"faces_{lvl}"] = cfaces.astype(np.int32)
        arrays[f"spirals_{lvl}"] = hierarchy.spiral_indices(coarse, cfaces, SPIRAL_LENGTH).astype(np.int32)
        arrays[f"up_{lvl}_rows"] = up.row.astype(np.int32)
        arrays[f"up_{lvl}_cols"] = up.col.astype(np.int32)
        arrays[f"up_{lvl}_vals"] = up.data.astype(np.float32)
        upsample_err = np.linalg.norm(up.tocsr() @ coarse - level_verts, axis=1) * 1000
        levels.append({
            "vertices": len(kept), "faces": len(cfaces),
            "pieces": np.bincount(level_comp[kept]).tolist(),
            "upsample_error_mm_mean": round(float(upsample_err.mean()), 3),
            "upsample_error_mm_max": round(float(upsample_err.max()), 3),
        })  # fmt: skip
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
    arrays["meta_json"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out)
    return meta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "assets" / "template.npz")
    meta = build(ap.parse_args().out)
    print(json.dumps(meta, indent=1))


if __name__ == "__main__":
    main()
