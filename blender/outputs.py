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


# modifiers that move vertices: NIT's result already holds their effect, so a result leaves them out
DEFORMING_MODIFIERS = {
    "ARMATURE",
    "CAST",
    "CLOTH",
    "CORRECTIVE_SMOOTH",
    "CURVE",
    "DISPLACE",
    "HOOK",
    "LAPLACIANDEFORM",
    "LAPLACIANSMOOTH",
    "LATTICE",
    "MESH_CACHE",
    "MESH_DEFORM",
    "MESH_SEQUENCE_CACHE",
    "SHRINKWRAP",
    "SIMPLE_DEFORM",
    "SMOOTH",
    "SOFT_BODY",
    "SURFACE_DEFORM",
    "WARP",
    "WAVE",
}


class Result:
    """A result object and ``mix`` (V, 3), the offset that its own shape keys add to its Basis as
    they stand: NIT's keys subtract it, so that the object shows exactly NIT's result while the
    identity's own keys (an MPFB human's phenotype) keep their values."""

    def __init__(self, obj, mix):
        self.obj, self.mix = obj, mix


def new_result_object(context, identity, name: str, placed_at, n_vertices: int) -> Result:
    """A copy of the identity object as the identity shows itself: its mesh with UVs, materials
    and shape keys, its vertex groups and its modifiers (an MPFB mask among them) except those
    that deform, which NIT's result already carries; no parent, constraints or animation of its
    own. It stands at ``placed_at``'s world matrix, linked beside it. ``n_vertices`` is the
    result's count, which must be the mesh's."""
    import numpy as np

    check_result_count(identity, n_vertices)
    me = identity.data.copy()
    me.name = unique_name(bpy.data.meshes, name)
    obj = identity.copy()
    obj.data = me
    obj.name = unique_name(bpy.data.objects, name)  # never takes the name of an earlier result
    try:
        obj.parent = None
        obj.animation_data_clear()
        obj.constraints.clear()
        for mod in [m for m in obj.modifiers if m.type in DEFORMING_MODIFIERS]:
            obj.modifiers.remove(mod)
        if me.shape_keys is not None:
            me.shape_keys.animation_data_clear()  # never share the identity's keyframes
        obj.matrix_world = without_shear(placed_at.matrix_world)
        collections = placed_at.users_collection or (context.scene.collection,)
        collections[0].objects.link(obj)
        mix = np.zeros((len(me.vertices), 3), dtype=np.float64)
        if me.shape_keys is None:
            obj.shape_key_add(name="Basis", from_mix=False)
        elif len(me.shape_keys.key_blocks) > 1:
            mix = _shape_key_mix(obj)
    except Exception:
        remove_object(obj)
        raise
    return Result(obj, mix)


def without_shear(matrix):
    """A world matrix as location, rotation and scale alone: a sheared one (a non-uniformly scaled
    parent, turned) cannot be an object's own, and Blender would drop the shear only later, after
    the result's keys were computed against it."""
    from mathutils import Matrix

    loc, rot, scale = matrix.decompose()
    return Matrix.LocRotScale(loc, rot, scale)


def check_result_count(identity, n_vertices: int) -> None:
    """A NitError unless a result of ``n_vertices`` fits the identity's mesh, which it copies."""
    if n_vertices != len(identity.data.vertices):
        raise NitError(
            f"identity target {identity.name!r} has {len(identity.data.vertices):,} vertices but "
            f"{n_vertices:,} after its modifiers; the result copies its mesh, so the two must "
            "match: disable the modifiers that add or remove vertices"
        )


def unique_name(ids, name: str) -> str:
    """``name``, or the first free "name.001", "name.002"... among ``ids``: what a new data-block
    gets in every Blender, where renaming onto a taken name differs between versions."""
    if name not in ids:
        return name
    n = 1
    while f"{name}.{n:03d}" in ids:
        n += 1
    return f"{name}.{n:03d}"


def _shape_key_mix(obj):
    """(V, 3) what the object's shape keys add to its Basis at their current values."""
    import numpy as np

    n = len(obj.data.vertices)
    basis, mixed = np.empty(3 * n, dtype=np.float32), np.empty(3 * n, dtype=np.float32)
    obj.data.shape_keys.reference_key.data.foreach_get("co", basis)
    kb = obj.shape_key_add(name="NIT mix", from_mix=True)
    try:
        kb.data.foreach_get("co", mixed)
    finally:
        obj.shape_key_remove(kb)
    return (mixed.astype(np.float64) - basis).reshape(n, 3)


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


def add_shape_key(result: Result, name: str, world: np.ndarray, value: float):
    """A shape key that shows ``world`` (V, 3) points on the result at value 1; set to ``value``."""
    import numpy as np

    obj = result.obj
    kb = obj.shape_key_add(name=name, from_mix=False)
    local = to_local(world, obj.matrix_world) - result.mix
    kb.data.foreach_set("co", local.astype(np.float32).ravel())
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


def cache_folder(folder: str = "") -> str:
    """Where PC2 caches go: ``folder`` (a batch run names the one beside its output), else
    <blend folder>/<blend name>_nit; "" when the .blend was never saved."""
    if folder:
        return bpy.path.abspath(folder)
    blend = bpy.data.filepath
    if not blend:
        return ""
    stem = os.path.splitext(os.path.basename(blend))[0]
    return os.path.join(os.path.dirname(blend), f"{stem}_nit")


def choose_output(output: str, n_frames: int, folder: str = "") -> tuple[str, str | None]:
    """(the output an animation of n frames gets, a warning or None), decided before any work:
    "AUTO" is shape keys up to the core's limit and a PC2 cache beyond where a cache folder can
    be written; "PC2" needs one."""
    where = cache_folder(folder)
    if output == "AUTO":
        if n_frames <= nit.SHAPE_KEY_FRAME_LIMIT:
            return "SHAPE_KEYS", None
        if not where:
            return "SHAPE_KEYS", f"{n_frames} frames as shape keys: save the .blend for a PC2 cache"
        problem = nit.cannot_write_in(where)
        if problem:
            return "SHAPE_KEYS", f"{n_frames} frames as shape keys: {where}: {problem}"
        return "PC2", None
    if output == "PC2":
        if not where:
            raise NitError("the PC2 cache is written beside the .blend: save the file first")
        problem = nit.cannot_write_in(where)
        if problem:
            raise NitError(f"the PC2 cache cannot go in {where} ({problem}); nothing was made")
    return output, None


def reserve_pc2(obj_name: str, folder: str = "") -> str:
    """A new, empty <cache folder>/<object name>.pc2 (numbered past any other), created
    exclusively: two Blender instances baking the same name never share a file."""
    where = cache_folder(folder)
    os.makedirs(where, exist_ok=True)
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in obj_name)
    n = 0
    while True:
        path = os.path.join(where, f"{safe}.pc2" if n == 0 else f"{safe}.{n:03d}.pc2")
        try:
            os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
            return path
        except FileExistsError:
            n += 1


class ShapeKeySink:
    """Retargeted frames as they come, a shape key each; keyed 0/1 frame by frame at the end."""

    def __init__(self, result: Result, frames: list[int]):
        self.result, self.frames, self.names, self.written = result, frames, [], 0

    def __enter__(self) -> ShapeKeySink:
        return self

    def write(self, start: int, worlds: np.ndarray) -> None:
        """Frames ``start`` .. of the clip, (n, V, 3) world space."""
        for j, world in enumerate(worlds):
            name = f"NIT frame {self.frames[start + j]}"
            self.names.append(add_shape_key(self.result, name, world, 0.0).name)
        self.written = start + len(worlds)

    def __exit__(self, kind, *_) -> None:
        if kind is None:
            key_shape_frames(self.result.obj, self.names, self.frames)


class PC2Sink:
    """Retargeted frames as they come, into the PC2 file ``path`` (from ``reserve_pc2``), which
    a Mesh Cache modifier first in the stack plays from the first frame at the end."""

    def __init__(self, result: Result, frames: list[int], path: str):
        self.result, self.frames, self.path, self.written = result, frames, path, 0
        n_points = len(result.obj.data.vertices)
        self.cache = nit.PC2Writer(path, len(frames), n_points, start=float(frames[0]))

    def __enter__(self) -> PC2Sink:
        self.cache.__enter__()
        return self

    def write(self, start: int, worlds: np.ndarray) -> None:
        import numpy as np

        self.cache.write(to_local(worlds, self.result.obj.matrix_world).astype(np.float32))
        self.written = start + len(worlds)

    def __exit__(self, kind, error, tb) -> None:
        self.cache.__exit__(kind, error, tb)
        if kind is None:
            obj = self.result.obj
            mod = obj.modifiers.new("NIT cache", "MESH_CACHE")
            mod.cache_format = "PC2"
            mod.filepath = bpy.path.relpath(self.path)
            mod.frame_start = float(self.frames[0])
            # first in the stack: it replaces every vertex, before a mask hides some of them
            obj.modifiers.move(len(obj.modifiers) - 1, 0)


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


def finish(context, obj, pose, identity, placement: str, method: str, **fields) -> None:
    """The last steps of every result: its provenance (``nit_*`` properties: the two objects, the
    method and ``fields``), its place, and the selection on it."""
    fields = {"pose_source": pose.name, "identity": identity.name, "method": method, **fields}
    for k, v in fields.items():
        obj[f"nit_{k}"] = v
    place(obj, pose, placement)
    for o in context.selected_objects:
        o.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
