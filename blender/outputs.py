# SPDX-License-Identifier: GPL-3.0-or-later
"""What the operators make: result objects that copy the identity's mesh, their shape keys and
keyframes, PC2 mesh caches beside the .blend, and the last steps (provenance, placement,
selection) that every result gets. A result that fails part-way is removed whole. numpy is
imported where it is used: Blender may register the add-on before numpy exists."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import bpy

from .. import nit_addon as nit
from . import NitError

if TYPE_CHECKING:
    import numpy as np

PLACEMENT_ITEMS = [
    (
        "AT_SOURCE",
        "At Pose Source",
        "The result stands where the pose source stands (it replaces it in the shot)",
    ),
    (
        "BESIDE",
        "Beside Pose Source",
        "The result stands one body width to the side of the pose source",
    ),
]
OUTPUT_ITEMS = [
    (
        "AUTO",
        "Automatic",
        f"Shape keys up to {nit.SHAPE_KEY_FRAME_LIMIT} frames, a PC2 mesh cache beyond",
    ),
    ("SHAPE_KEYS", "Shape Keys", "One shape key per frame, keyed 0/1: all inside the .blend"),
    (
        "PC2",
        "Mesh Cache (PC2)",
        "A PC2 file in <blend name>_nit/ beside the .blend, read by a Mesh Cache modifier: light "
        "for long clips",
    ),
]


def to_local(world: np.ndarray, matrix) -> np.ndarray:
    """(..., V, 3) world-space points in the object space of a world ``matrix``."""
    import numpy as np

    m = np.linalg.inv(np.array(matrix, dtype=np.float64))
    return world @ m[:3, :3].T + m[:3, 3]


def result_name(identity, pose, method: str) -> str:
    """ "Bruno in Ada"; a geometric-prior result says so: "Bruno in Ada (prior)"."""
    return f"{identity.name} in {pose.name}" + (" (prior)" if method == "PRIOR" else "")


def identity_basis(identity, ident_body, pose) -> np.ndarray:
    """The identity's own shape (its evaluated world mesh, ``ident_body.given``), moved by the
    offset between the two objects: the result's Basis."""
    import numpy as np

    shift = np.array(pose.matrix_world.translation) - np.array(identity.matrix_world.translation)
    return ident_body.given + shift


def new_result_object(context, identity, name: str, placed_at, basis_world: np.ndarray):
    """A new object with a copy of the identity's mesh (UVs, materials, vertex groups kept, its own
    shape keys dropped), at ``placed_at``'s world matrix, linked beside it; Basis =
    ``basis_world``."""
    import numpy as np

    if len(basis_world) != len(identity.data.vertices):
        raise NitError(
            f"identity target {identity.name!r} has {len(identity.data.vertices):,} vertices but "
            f"{len(basis_world):,} after its modifiers; the result copies its mesh, so the two "
            "must match: disable the modifiers that add or remove vertices"
        )
    me = identity.data.copy()
    me.name = name
    obj = bpy.data.objects.new(name, me)
    try:
        if me.shape_keys is not None:
            obj.shape_key_clear()
        for g in identity.vertex_groups:
            if g.name not in obj.vertex_groups:
                obj.vertex_groups.new(name=g.name)
        obj.matrix_world = placed_at.matrix_world.copy()
        local = to_local(basis_world, obj.matrix_world).astype(np.float32)
        me.vertices.foreach_set("co", local.ravel())
        me.update()
        collections = placed_at.users_collection or (context.scene.collection,)
        collections[0].objects.link(obj)
        obj.shape_key_add(name="Basis", from_mix=False)
    except Exception:
        remove_object(obj)
        raise
    return obj


def remove_object(obj) -> None:
    """Delete an object made by an operator, with its mesh, shape keys' action and drivers."""
    if obj is None:
        return
    me = obj.data
    key = me.shape_keys if me is not None else None
    action = key.animation_data.action if key is not None and key.animation_data else None
    bpy.data.objects.remove(obj, do_unlink=True)
    if me is not None and me.users == 0:
        bpy.data.meshes.remove(me)
    if action is not None and action.users == 0:
        bpy.data.actions.remove(action)


def add_shape_key(obj, name: str, world: np.ndarray, value: float):
    """A shape key of ``world`` (V, 3) points at ``value``."""
    import numpy as np

    kb = obj.shape_key_add(name=name, from_mix=False)
    kb.data.foreach_set("co", to_local(world, obj.matrix_world).astype(np.float32).ravel())
    kb.value = value  # a new key starts at 1.0 in Blender 5.0: set it explicitly
    return kb


def _fcurves(id_data, action):
    """The F-curve collection for ``id_data``'s slot in ``action``: Blender 5.0's layered actions
    (a channelbag per slot), or ``action.fcurves`` before them."""
    if hasattr(action, "layers") and len(action.layers):
        strip = action.layers[0].strips[0]
        return strip.channelbag(id_data.animation_data.action_slot, ensure=True).fcurves
    return action.fcurves


def key_shape_frames(obj, names: list[str], frames: list[int]) -> None:
    """Key shape key ``names[k]`` to 1 at ``frames[k]`` and 0 at the neighbouring frames (linear in
    between, so sub-frames blend two neighbours), every F-curve filled in bulk."""
    import numpy as np

    key = obj.data.shape_keys
    first = key.key_blocks[names[0]]
    # creates the action, and in 5.0 its layer, strip and slot
    first.keyframe_insert("value", frame=frames[0])
    fcurves = _fcurves(key, key.animation_data.action)
    for k, (name, f) in enumerate(zip(names, frames, strict=True)):
        path = f'key_blocks["{bpy.utils.escape_identifier(name)}"].value'
        fc = fcurves.find(path) or fcurves.new(path)
        fc.keyframe_points.clear()
        pts = [(f, 1.0)]
        if k > 0:
            pts.insert(0, (frames[k - 1], 0.0))
        if k + 1 < len(frames):
            pts.append((frames[k + 1], 0.0))
        fc.keyframe_points.add(len(pts))
        fc.keyframe_points.foreach_set("co", np.array(pts, dtype=np.float32).ravel())
        linear = np.ones(len(pts), dtype=np.int32)
        fc.keyframe_points.foreach_set("interpolation", linear)
        fc.update()


def choose_output(output: str, n_frames: int) -> tuple[str, str | None]:
    """(the output an animation of n frames gets, a warning or None): "AUTO" is shape keys up to
    the core's limit and a PC2 cache beyond, which needs a saved .blend to sit beside."""
    if output == "AUTO":
        if n_frames <= nit.SHAPE_KEY_FRAME_LIMIT:
            return "SHAPE_KEYS", None
        if not bpy.data.filepath:
            return (
                "SHAPE_KEYS",
                f"{n_frames} frames as shape keys: save the .blend to get a PC2 cache",
            )
        return "PC2", None
    if output == "PC2" and not bpy.data.filepath:
        raise NitError("the PC2 cache is written beside the .blend: save the file first")
    return output, None


def pc2_path(obj_name: str) -> str:
    """<blend folder>/<blend name>_nit/<object name>.pc2, numbered rather than overwrite another
    cache."""
    blend = bpy.data.filepath
    stem = os.path.splitext(os.path.basename(blend))[0]
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in obj_name)
    path = os.path.join(os.path.dirname(blend), f"{stem}_nit", f"{safe}.pc2")
    n = 1
    while os.path.exists(path):
        path = os.path.join(os.path.dirname(blend), f"{stem}_nit", f"{safe}.{n:03d}.pc2")
        n += 1
    return path


def add_mesh_cache(obj, results_world: np.ndarray, start: int) -> str:
    """Write (T, V, 3) world-space frames as a PC2 file beside the .blend and play them on ``obj``
    with a Mesh Cache modifier from frame ``start``; returns the file's path."""
    import numpy as np

    path = pc2_path(obj.name)
    local = np.stack([to_local(r, obj.matrix_world) for r in results_world]).astype(np.float32)
    nit.write_pc2(path, local, start=float(start))
    mod = obj.modifiers.new("NIT cache", "MESH_CACHE")
    mod.cache_format = "PC2"
    mod.filepath = bpy.path.relpath(path)
    mod.frame_start = float(start)
    return path


def place(obj, pose, placement: str) -> None:
    """Move a finished result beside the pose source if asked (its shape keys are already
    local)."""
    if placement != "BESIDE":
        return
    import numpy as np
    from mathutils import Vector

    corners = np.array([pose.matrix_world @ Vector(c) for c in pose.bound_box])
    width = float(np.ptp(corners[:, 0])) if len(corners) else 1.0
    obj.location.x += 1.5 * max(width, 0.6)  # results have no parent: location is world space


def finish(context, obj, pose, placement: str, **fields) -> None:
    """The last steps of every result: its provenance (``nit_*`` properties), its place, and the
    selection on it."""
    for k, v in fields.items():
        obj[f"nit_{k}"] = v
    place(obj, pose, placement)
    for o in context.selected_objects:
        o.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
