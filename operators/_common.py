# SPDX-License-Identifier: GPL-3.0-or-later
"""What the operators share: finding the core and its dependencies, reading evaluated meshes,
checking the topology, and writing result objects, shape keys, keyframes and mesh caches. bpy only;
the core (``nit_addon``, which needs torch) is imported on first use, never at register time."""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
import time

import bpy

from .._site import ROOT_PACKAGE, add_site_to_path, remove_site_from_path, site_folder  # noqa: F401

try:
    import numpy as np
except (
    ImportError
):  # Debian's Blender 3.4 has no numpy: it comes with the dependencies (see core())
    np = None

N_TEMPLATE = 13718  # nit_addon.template.N_VERTICES, repeated so that the check needs no torch
N_BASE_MESH = 19158  # the MakeHuman / MPFB base mesh with helpers
ACCEPTED_COUNTS = (
    f"{N_TEMPLATE:,} (the NIT / anny template) or {N_BASE_MESH:,} (the MakeHuman / MPFB base mesh)"
)
DEPENDENCIES = ("numpy", "torch", "scipy", "safetensors")
PRIOR_DEPENDENCIES = ("numpy",)  # the geometric prior runs on Blender's own numpy
METHOD_ITEMS = [
    (
        "NETWORK",
        "Neural (NIT)",
        "The trained network on the geometric prior, with test-time fine-tuning",
    ),
    ("PRIOR", "Geometric prior", "Rotation-only deformation transfer: no network, no weights file"),
]


class NitError(Exception):
    """A problem the user can fix; its message is reported as it is, with no traceback."""


# --- dependencies -------------------------------------------------------------------------------


def missing_dependencies(method: str = "NETWORK") -> list[str]:
    """The dependencies of a method ("NETWORK" or "PRIOR") that cannot be imported (cheap: imported
    ones are not looked up again)."""

    def missing(m: str) -> bool:
        if sys.modules.get(m) is not None:
            return False
        if m in sys.modules:  # None: imports of it are blocked
            return True
        try:
            return importlib.util.find_spec(m) is None
        except (ImportError, ValueError):
            return True

    return [m for m in (PRIOR_DEPENDENCIES if method == "PRIOR" else DEPENDENCIES) if missing(m)]


def torch_version() -> str | None:
    """The installed torch's version, from its metadata (cheap enough for a panel's draw)."""
    if missing_dependencies():
        return None
    import importlib.metadata

    try:
        return importlib.metadata.version("torch")
    except importlib.metadata.PackageNotFoundError:
        return getattr(sys.modules.get("torch"), "__version__", "unknown version")


def core(method: str = "NETWORK"):
    """The nit_addon package, or a NitError that says how to get what the method needs. The
    geometric prior ("PRIOR") needs numpy alone; the network needs torch too."""
    missing = missing_dependencies(method)
    if missing:
        hint = (
            " (or choose the Geometric prior method, which needs only numpy)"
            if "numpy" not in missing
            else ""
        )
        raise NitError(
            f"NIT's {'geometric prior' if method == 'PRIOR' else 'network'} needs "
            f"{', '.join(missing)}, which Blender's Python cannot import: use Install Dependencies "
            f"in the NIT panel or the add-on preferences{hint}"
        )
    global np
    if np is None:
        import numpy as np
    return importlib.import_module(f"{ROOT_PACKAGE}.nit_addon")


def preferences(context=None):
    context = context or bpy.context
    addon = context.preferences.addons.get(ROOT_PACKAGE)
    return addon.preferences if addon is not None else None


_MODELS: dict[tuple, object] = {}


def load_network(context=None):
    """The network named by the preferences (the shipped weights by default), loaded once per
    file."""
    nit = core()
    prefs = preferences(context)
    path = (
        bpy.path.abspath(prefs.weights_path) if prefs is not None and prefs.weights_path else None
    )
    device = (prefs.device if prefs is not None else "") or "cpu"
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise NitError(
                "the preferences ask for CUDA, but torch sees no GPU: choose CPU in the preferences"
            )
    stamp = os.stat(path).st_mtime_ns if path and os.path.exists(path) else 0
    key = (path, stamp, device)
    if key not in _MODELS:
        try:
            model = nit.load_model(path)
        except ValueError as e:  # WeightsError
            raise NitError(
                f"{e}. Choose another weights file in the preferences, or use the Geometric prior "
                "method, which needs no weights"
            ) from e
        _MODELS.clear()
        _MODELS[key] = model.to(device)
    return _MODELS[key]


REFINE_DESCRIPTION = (
    "Combine four answers, weighted: the direct one, the mirrored one, and the reverse question "
    "through deformation transfer (about 0.2 s more a body; see the README)"
)


def default_finetune_steps(context=None) -> int:
    prefs = preferences(context)
    return int(prefs.finetune_steps) if prefs is not None else 50


# --- inputs -------------------------------------------------------------------------------------


def settings(context):
    return getattr(context.scene, "nit", None)


def find_object(name: str, role: str):
    obj = bpy.data.objects.get(name)
    if obj is None:
        raise NitError(f"{role}: there is no object named {name!r}")
    if obj.type != "MESH":
        kind = obj.type.lower().replace("_", " ")
        article = "an" if kind[0] in "aeiou" else "a"
        raise NitError(
            f"{role}: {obj.name!r} is {article} {kind}, not a mesh; pick the character's body mesh"
        )
    return obj


def is_body_count(n: int) -> bool:
    """Whether a mesh of n vertices can be a NIT body (the template, or the MakeHuman base mesh)."""
    return n in (N_TEMPLATE, N_BASE_MESH)


def count_problem(obj, role: str) -> str | None:
    """Why a mesh object cannot be used, from its vertex count alone (no evaluation), or None."""
    n = len(obj.data.vertices)
    if is_body_count(n):
        return None
    return f"{role} {obj.name!r} has {n:,} vertices; NIT accepts {ACCEPTED_COUNTS}"


def body_object(name: str, role: str):
    """The mesh object called ``name``, checked for its vertex count before any work, or a
    NitError."""
    obj = find_object(name, role)
    problem = count_problem(obj, role)
    if problem:
        raise NitError(problem)
    return obj


def finetune_steps(context, requested: int) -> int:
    """An operator's fine-tune steps: -1 means the preferences' default."""
    return requested if requested >= 0 else default_finetune_steps(context)


def pick_pair(context, pose_name: str, identity_name: str):
    """(pose object, identity object) from the names, else the panel's pickers, else the selection
    (active = identity, the other selected object = pose source)."""
    s = settings(context)
    if not pose_name and s is not None and s.pose_object is not None:
        pose_name = s.pose_object.name
    if not identity_name and s is not None and s.identity_object is not None:
        identity_name = s.identity_object.name
    if not pose_name or not identity_name:
        active = context.view_layer.objects.active if context.view_layer else None
        others = [o for o in context.selected_objects if o != active]
        if not identity_name and active is not None:
            identity_name = active.name
        if not pose_name and len(others) == 1:
            pose_name = others[0].name
    if not pose_name:
        raise NitError(
            "no pose source: set it in the NIT panel, or select it together with the identity "
            "(active)"
        )
    if not identity_name:
        raise NitError("no identity target: set it in the NIT panel, or make it the active object")
    pose, ident = (
        find_object(pose_name, "pose source"),
        find_object(identity_name, "identity target"),
    )
    if pose == ident:
        raise NitError(
            f"{pose.name!r} is both the pose source and the identity target; pick two characters"
        )
    return body_object(pose.name, "pose source"), body_object(ident.name, "identity target")


def world_vertices(obj, depsgraph, role: str) -> np.ndarray:
    """The evaluated mesh (armature, shape keys and modifiers applied) in world space, (V, 3)
    float64."""
    ev = obj.evaluated_get(depsgraph)
    if not ev.is_evaluated:
        raise NitError(
            f"{role} {obj.name!r} is disabled in the viewport or in an excluded collection, so "
            "Blender does not evaluate its deformation: enable it, then retry"
        )
    me = ev.to_mesh()
    try:
        n = len(me.vertices)
        if not is_body_count(n):
            raise NitError(
                f"{role} {obj.name!r} has {n:,} vertices after its modifiers; NIT accepts "
                f"{ACCEPTED_COUNTS}. Disable the modifiers that add or remove vertices"
            )
        out = np.empty((n, 3), dtype=np.float32)
        me.vertices.foreach_get("co", out.ravel())
    finally:
        ev.to_mesh_clear()
    m = np.array(ev.matrix_world, dtype=np.float64)
    return out.astype(np.float64) @ m[:3, :3].T + m[:3, 3]


def read_body(nit, obj, depsgraph, role: str) -> tuple[np.ndarray, np.ndarray]:
    """(the evaluated mesh in world space, as it is; the checked (13718, 3) body) for one object."""
    world = world_vertices(obj, depsgraph, role)
    return world, check_body(nit, world, role, obj)


def check_body(nit, verts: np.ndarray, role: str, obj) -> np.ndarray:
    """nit_addon's checks (NaNs, units) with a Blender-flavoured message; returns the (13718, 3)
    body."""
    try:
        return nit.validate.as_body(verts, f"{role} {obj.name!r}")
    except ValueError as e:
        hint = ""
        if "centimetres" in str(e):
            hint = " (in Blender: give the object a scale of 0.01, then retry)"
        raise NitError(f"{e}{hint}") from e


# --- outputs ------------------------------------------------------------------------------------


def to_local(world: np.ndarray, matrix) -> np.ndarray:
    m = np.linalg.inv(np.array(matrix, dtype=np.float64))
    return world @ m[:3, :3].T + m[:3, 3]


def result_name(identity, pose, method: str) -> str:
    """ "Bruno in Ada"; a geometric-prior result says so: "Bruno in Ada (prior)"."""
    return f"{identity.name} in {pose.name}" + (" (prior)" if method == "PRIOR" else "")


def new_result_object(context, identity, name: str, placed_at, basis_world: np.ndarray):
    """A new object with a copy of the identity's mesh (UVs, materials, vertex groups kept, its own
    shape keys dropped), at ``placed_at``'s world matrix, linked beside it; Basis =
    ``basis_world``."""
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
        me.vertices.foreach_set(
            "co", to_local(basis_world, obj.matrix_world).astype(np.float32).ravel()
        )
        me.update()
        collections = placed_at.users_collection or (context.scene.collection,)
        collections[0].objects.link(obj)
        obj.shape_key_add(name="Basis", from_mix=False)
    except Exception:
        remove_object(obj)
        raise
    return obj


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


def place(obj, pose, placement: str) -> None:
    """Move a finished result beside the pose source if asked (its shape keys are already local)."""
    if placement != "BESIDE":
        return
    corners = np.array(
        [pose.matrix_world @ __import__("mathutils").Vector(c) for c in pose.bound_box]
    )
    width = float(np.ptp(corners[:, 0])) if len(corners) else 1.0
    obj.location.x += 1.5 * max(width, 0.6)  # results have no parent: location is world space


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
    kb = obj.shape_key_add(name=name, from_mix=False)
    kb.data.foreach_set("co", to_local(world, obj.matrix_world).astype(np.float32).ravel())
    kb.value = value  # a new key starts at 1.0 in Blender 5.0: set it explicitly
    return kb


_FOLLOWERS: dict[bytes, object] = {}


def result_to_mesh(nit, result: np.ndarray, identity_world: np.ndarray) -> np.ndarray:
    """A (13718, 3) result in the vertex count of the identity's mesh: 19,158-vertex MakeHuman
    meshes get their helpers back, following the body (the helper map is built once per
    identity)."""
    if len(identity_world) == N_TEMPLATE:
        return result
    key = identity_world.tobytes()
    if key not in _FOLLOWERS:
        makehuman = importlib.import_module(f"{nit.__name__}.makehuman")
        _FOLLOWERS.clear()
        _FOLLOWERS[key] = makehuman.HelperFollower(identity_world)
    return _FOLLOWERS[key].apply(result)


def _fcurves(id_data, action):
    """The F-curve collection for ``id_data``'s slot in ``action``: Blender 5.0's layered actions (a
    channelbag per slot), or ``action.fcurves`` before them."""
    if hasattr(action, "layers") and len(action.layers):
        strip = action.layers[0].strips[0]
        return strip.channelbag(id_data.animation_data.action_slot, ensure=True).fcurves
    return action.fcurves


def key_shape_frames(obj, names: list[str], frames: list[int]) -> None:
    """Key shape key ``names[k]`` to 1 at ``frames[k]`` and 0 at the neighbouring frames (linear in
    between, so sub-frames blend two neighbours), every F-curve filled in bulk."""
    key = obj.data.shape_keys
    first = key.key_blocks[names[0]]
    first.keyframe_insert(
        "value", frame=frames[0]
    )  # creates the action, and in 5.0 its layer, strip and slot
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
        fc.keyframe_points.foreach_set("interpolation", np.ones(len(pts), dtype=np.int32))  # LINEAR
        fc.update()


def write_pc2(path: str, frames_local: np.ndarray, start: float, rate: float = 1.0) -> None:
    """A PC2 point cache ((T, V, 3) object-space frames), atomically: all of it or nothing."""
    t, v, _ = frames_local.shape
    header = np.zeros(
        1,
        dtype=[
            ("magic", "S12"),
            ("version", "<i4"),
            ("points", "<i4"),
            ("start", "<f4"),
            ("rate", "<f4"),
            ("samples", "<i4"),
        ],
    )
    header[0] = (b"POINTCACHE2\0", 1, v, start, rate, t)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            f.write(header.tobytes())
            f.write(np.ascontiguousarray(frames_local, dtype="<f4").tobytes())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


class Progress:
    """Progress for one operator run: the window's progress cursor and status bar in the UI, a line
    per step in background mode, with an ETA from the average so far."""

    def __init__(self, context, label: str, total: int):
        self.context, self.label, self.total = context, label, max(int(total), 1)
        self.t0 = time.perf_counter()
        self.background = bpy.app.background
        self.last_print = 0.0
        wm = context.window_manager if not self.background else None
        if wm is not None:
            wm.progress_begin(0, self.total)

    def eta(self, done: int) -> float:
        el = time.perf_counter() - self.t0
        return el / done * (self.total - done) if done else float("nan")

    def text(self, phase: str, done: int) -> str:
        eta = self.eta(done)
        return f"{self.label}: {phase} {done}/{self.total}" + (
            f", about {eta:.0f} s left" if eta == eta else ""
        )

    def update(self, phase: str, done: int) -> None:
        msg = self.text(phase, done)
        if self.background:
            now = time.perf_counter()
            if now - self.last_print > 1.0 or done >= self.total:
                print(msg, flush=True)
                self.last_print = now
            return
        self.context.window_manager.progress_update(done)
        ws = getattr(self.context, "workspace", None)
        if ws is not None:
            ws.status_text_set(f"{msg}  (Esc cancels)")

    def end(self) -> None:
        if self.background:
            return
        self.context.window_manager.progress_end()
        ws = getattr(self.context, "workspace", None)
        if ws is not None:
            ws.status_text_set(None)
