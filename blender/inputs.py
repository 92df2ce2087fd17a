# SPDX-License-Identifier: GPL-3.0-or-later
"""Which objects an operator works on, and their bodies: the one resolver of the (pose source,
identity) pair that the operators run and the panel's greying asks, and the evaluated mesh of an
object read as a checked body of the core."""

from __future__ import annotations

import time
from collections.abc import Sequence
from contextlib import contextmanager

import bpy

from .. import nit_addon as nit
from . import NitError


def settings(context):
    """The panel's inputs (``scene.nit``), or None before the add-on registered them."""
    return getattr(context.scene, "nit", None)


def _article(kind: str) -> str:
    return "an" if kind[0] in "aeiou" else "a"


def find_object(name: str, role: str):
    """The mesh object called ``name``, or a NitError that says what it is instead."""
    obj = bpy.data.objects.get(name)
    if obj is None:
        raise NitError(f"{role}: there is no object named {name!r}", short=f"No object {name!r}")
    if obj.type != "MESH":
        kind = obj.type.lower().replace("_", " ")
        raise NitError(
            f"{role}: {obj.name!r} is {_article(kind)} {kind}, not a mesh; pick the character's "
            "body mesh",
            short=f"{LABELS.get(role, role)} is not a mesh",
        )
    return obj


def is_body_count(n: int) -> bool:
    """Whether a mesh of n vertices can be a NIT body (the template, or the MakeHuman base mesh)."""
    return n in nit.ACCEPTED_VERTEX_COUNTS


MIN_FOREIGN_VERTICES = 300  # a mesh of another topology is registered (nit.register)


# role in messages -> its name on the panel
LABELS = {
    "pose source": "Pose source",
    "identity target": "Identity",
    "identity A": "Identity",
    "identity B": "Morph To",
}


# modifiers that hide base-mesh vertices without moving them: left out when a body is read
HIDING_MODIFIERS = {"MASK"}
# vertex groups that every MPFB human carries on its base mesh
MPFB_GROUPS = {"body", "HelperGeometry", "JointCubes"}


def is_mpfb_human(obj) -> bool:
    return MPFB_GROUPS <= set(obj.vertex_groups.keys())


def check_count(obj, role: str):
    """``obj``, checked by its vertex count alone (no evaluation), or a NitError."""
    n = len(obj.data.vertices)
    if not is_body_count(n) and is_mpfb_human(obj):
        raise NitError(
            f"{role} {obj.name!r} is an MPFB human with {n:,} of its base mesh's "
            f"{nit.N_BASE_MESH_VERTICES:,} vertices: its helper geometry (eyes, teeth, tongue, "
            "joint cubes, clothes helpers) was deleted, and NIT reads the whole base mesh. Make "
            "the human again, or undo the deletion (MPFB's Hide helpers mask hides them)",
            short=f"{LABELS.get(role, role)}: MPFB human without its helpers",
        )
    if not is_body_count(n) and n < MIN_FOREIGN_VERTICES:
        raise NitError(
            f"{role} {obj.name!r} has {n:,} vertices; NIT accepts {nit.ACCEPTED_COUNTS_TEXT}, or "
            f"a humanoid mesh of any other topology with {MIN_FOREIGN_VERTICES} vertices or more",
            short=f"{LABELS.get(role, role)}: {n:,} vertices, not a body",
        )
    return obj


def _picked(s, attr: str) -> str:
    obj = getattr(s, attr, None) if s is not None else None
    return obj.name if obj is not None else ""


def pick_pair(context, pose: str = "", identity: str = "", use_selection: bool = True):
    """(pose source, identity target) mesh objects, checked by vertex count: the named objects,
    else the panel's pickers, else (``use_selection``) the selection, the active object being the
    identity and the one other selected object the pose source."""
    s = settings(context)
    pose, identity = pose or _picked(s, "pose_object"), identity or _picked(s, "identity_object")
    if use_selection and not (pose and identity):
        active = context.view_layer.objects.active if context.view_layer else None
        others = [o for o in context.selected_objects if o != active]
        if not identity and active is not None:
            identity = active.name
        if not pose and len(others) == 1:
            pose = others[0].name
    where = " or pass its name"
    if use_selection:
        where = ", or select it together with the identity (active)"
    if not pose:
        raise NitError(
            f"no pose source: set it in the NIT panel{where}", short="Pick a pose source"
        )
    if not identity:
        where = ", or make it the active object" if use_selection else " or pass its name"
        raise NitError(
            f"no identity target: set it in the NIT panel{where}", short="Pick an identity"
        )
    pose_obj, ident_obj = find_object(pose, "pose source"), find_object(identity, "identity target")
    if pose_obj == ident_obj:
        raise NitError(
            f"{pose_obj.name!r} is both the pose source and the identity target; pick two "
            "characters",
            short="Pick two different objects",
        )
    return check_count(pose_obj, "pose source"), check_count(ident_obj, "identity target")


def pick_morph(context, identity_a: str = "", identity_b: str = "", pose: str = ""):
    """(pose source, identity A, identity B) for a morph: the named objects, else the panel's
    pose source, identity and Morph To; checked by vertex count."""
    s = settings(context)
    names = (
        pose or _picked(s, "pose_object"),
        identity_a or _picked(s, "identity_object"),
        identity_b or _picked(s, "identity_b"),
    )
    roles = ("pose source", "identity A", "identity B")
    shorts = ("Pick a pose source", "Pick an identity", "Set Morph To first")
    for name, role, short in zip(names, roles, shorts, strict=True):
        if not name:
            raise NitError(f"no {role}: set it in the NIT panel or pass its name", short=short)
    objs = [find_object(n, r) for n, r in zip(names, roles, strict=True)]
    if objs[1] == objs[2]:
        raise NitError(
            f"{objs[1].name!r} is both identity A and identity B; pick two characters",
            short="Morph To is the identity",
        )
    return tuple(check_count(o, r) for o, r in zip(objs, roles, strict=True))


def problem(context, morph: bool = False) -> str | None:
    """Why the panel's own inputs cannot run (the short reason beside a greyed-out button), or
    None: the operators' own resolver, on the pickers alone."""
    try:
        pick_pair(context, use_selection=False)
        if morph:
            pick_morph(context)
    except NitError as e:
        return e.short
    return None


@contextmanager
def unmasked(*objects):
    """The objects' hiding modifiers (MASK: MPFB hides its helpers so) switched off while bodies
    are read, so that Blender evaluates the whole base mesh; every one is switched back after."""
    switched = []
    try:
        for obj in objects:
            for mod in obj.modifiers:
                if mod.type in HIDING_MODIFIERS and mod.show_viewport:
                    mod.show_viewport = False
                    switched.append(mod)
        yield
    finally:
        for mod in switched:
            mod.show_viewport = True


def world_vertices(obj, depsgraph, role: str, faces: bool = False):
    """The evaluated mesh (armature, shape keys and modifiers applied) in world space, (V, 3)
    float64. Read it inside ``unmasked``, so that hiding modifiers do not count."""
    import numpy as np

    ev = obj.evaluated_get(depsgraph)
    if not ev.is_evaluated:
        raise NitError(
            f"{role} {obj.name!r} is disabled in the viewport or in an excluded collection, so "
            "Blender does not evaluate its deformation: enable it, then retry"
        )
    me = ev.to_mesh()
    try:
        n = len(me.vertices)
        if n != len(obj.data.vertices) and not is_body_count(n) and not faces:
            raise NitError(
                f"{role} {obj.name!r} has {n:,} vertices after its modifiers and "
                f"{len(obj.data.vertices):,} without: NIT reads the mesh as its modifiers leave it "
                "and needs the same vertices on every frame. Apply or disable the modifiers that "
                "add or remove vertices"
            )
        out = np.empty((n, 3), dtype=np.float32)
        me.vertices.foreach_get("co", out.ravel())
        tris = None
        if faces:
            me.calc_loop_triangles()
            tris = np.empty((len(me.loop_triangles), 3), dtype=np.int32)
            me.loop_triangles.foreach_get("vertices", tris.ravel())
    finally:
        ev.to_mesh_clear()
    m = np.array(ev.matrix_world, dtype=np.float64)
    world = out.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    return (world, tris) if faces else world


REGISTRATION_PROPERTY = "nit_registration"  # on the mesh data: the saved Registration, base64


def stored_registration(obj):
    """The registration kept with the object's mesh (``register_object``), or None."""
    import base64

    data = obj.data.get(REGISTRATION_PROPERTY) if obj.type == "MESH" else None
    if not data:
        return None
    try:
        return nit.load_registration(base64.b64decode(data))
    except ValueError:
        return None  # damaged: registered again


def registration_status(obj) -> str | None:
    """What the panel shows for a picked object: None on the template or the MakeHuman mesh."""
    if obj is None or obj.type != "MESH" or is_body_count(len(obj.data.vertices)):
        return None
    residual = obj.data.get(REGISTRATION_PROPERTY + "_residual_mm")
    n = obj.data.get(REGISTRATION_PROPERTY + "_vertices")
    if residual is None or n != len(obj.data.vertices):
        return "Not registered yet"
    return f"Registered, {residual:.1f} mm residual"


def registration_input(obj, depsgraph, role: str):
    """(its evaluated world vertices, their triangles, the stored Registration where the mesh's
    topology is unchanged, else None)."""
    world, tris = world_vertices(obj, depsgraph, role, faces=True)
    reg = stored_registration(obj)
    if reg is not None and reg.key != nit.topology_key(tris.astype("int64"), len(world)):
        reg = None
    return world, tris, reg


@contextmanager
def at_rest(obj, depsgraph):
    """The armatures that deform the object switched to their rest position while it is read for
    its registration (a body registers best standing, and the correspondence then serves every
    pose), each put back after; yields whether any was."""
    switched = []
    try:
        for mod in obj.modifiers:
            arm = mod.object if mod.type == "ARMATURE" and mod.show_viewport else None
            if arm is not None and arm.type == "ARMATURE" and arm.data.pose_position == "POSE":
                arm.data.pose_position = "REST"
                switched.append(arm.data)
        if switched:
            depsgraph.update()
        yield bool(switched)
    finally:
        for data in switched:
            data.pose_position = "POSE"
        if switched:
            depsgraph.update()


STANDING_PROBES = 8  # frames of the scene looked at for the one to register an unrigged mesh on


def standing_read(obj, depsgraph, role: str, world, tris, scene=None):
    """(world vertices, triangles) of the object to register it on: read again with its
    armatures at rest where any deforms it, else (given the scene) at its most standing frame
    (``most_standing_read``), else ``world`` and ``tris`` as read."""
    with at_rest(obj, depsgraph) as switched:
        if switched:
            return world_vertices(obj, depsgraph, role, faces=True)
    if scene is not None:
        return most_standing_read(obj, scene, role, world, tris), tris
    return world, tris


def most_standing_read(obj, scene, role: str, world, tris):
    """The object's world vertices at whichever of up to ``STANDING_PROBES`` frames spread over
    the scene's range (and the frame it is read at now, ``world``) it stands nearest a rest pose:
    a mesh cache, a shape-key animation or a simulation has no armature to stand it at rest, and
    a body registers best standing (a deep squat's correspondence read 12 other poses at 24.9 mm
    through the network, against 11.4 through one at rest). Frames whose mesh has other faces are
    skipped; the scene is put back on its frame. ``world`` where nothing moves."""
    import numpy as np

    here = scene.frame_current
    frames = np.unique(np.linspace(scene.frame_start, scene.frame_end, STANDING_PROBES).round())
    meshes = [world]
    try:
        for f in frames.astype(int):
            if f == here:
                continue
            scene.frame_set(int(f))
            v, t = world_vertices(obj, bpy.context.evaluated_depsgraph_get(), role, faces=True)
            if v.shape == world.shape and np.array_equal(t, tris) and not np.array_equal(v, world):
                meshes.append(v)
    finally:
        if scene.frame_current != here:
            scene.frame_set(here)
    return meshes[nit.most_standing(meshes, tris.astype(np.int64))]


def fit_registration(name: str, world, tris, role: str, progress=None):
    """A new fit of the mesh (30-50 s; no bpy, so that it may run in a thread); its refusal
    as a NitError that names the object."""
    try:
        return nit.register(world, tris, progress=progress)
    except ValueError as e:
        raise NitError(f"{role} {name!r}: {e}") from e


def store_registration(obj, reg) -> None:
    """Keep the registration with the object's mesh data (in the .blend)."""
    import base64

    obj.data[REGISTRATION_PROPERTY] = base64.b64encode(reg.to_bytes()).decode()
    obj.data[REGISTRATION_PROPERTY + "_residual_mm"] = round(reg.residual_mm, 3)
    obj.data[REGISTRATION_PROPERTY + "_vertices"] = reg.n_vertices


def register_object(obj, depsgraph, role: str, progress=None, scene=None):
    """(the object's Registration, its evaluated world vertices as read for it): the stored
    registration where its mesh's topology is unchanged, else a new fit of the evaluated mesh
    with its armatures at rest (without one, and given the scene: at its most standing frame,
    ``most_standing_read``), stored in the .blend with the mesh data."""
    world, tris, reg = registration_input(obj, depsgraph, role)
    if reg is None:
        rest, rest_tris = standing_read(obj, depsgraph, role, world, tris, scene)
        reg = fit_registration(obj.name, rest, rest_tris, role, progress)
        store_registration(obj, reg)
    return reg, world


def read_input(obj, depsgraph, role: str, scene=None):
    """(what the core takes as the body, its ``*_faces``): a checked Body and None on the template
    or the MakeHuman base mesh; the world vertices and the object's Registration on any other
    mesh (registered where it is not yet; ``scene``: see ``register_object``)."""
    n = len(obj.data.vertices)
    if is_body_count(n):
        return read_body(obj, depsgraph, role), None
    reg, world = register_object(obj, depsgraph, role, scene=scene)
    return world, reg


def read_body(obj, depsgraph, role: str):
    """The object's evaluated mesh in world space as a checked body of the core (``nit.Body``:
    its template vertices, and the world mesh as read in ``given``)."""
    world = world_vertices(obj, depsgraph, role)
    try:
        return nit.body(world, f"{role} {obj.name!r}")
    except nit.UnitsError as e:
        hint = (
            f" (in Blender: give the object a scale of {e.factor}, then retry)" if e.factor else ""
        )
        raise NitError(f"{e}{hint}") from e
    except ValueError as e:
        raise NitError(str(e)) from e


class FrameReader(Sequence):
    """An object's body at each of ``frames``, read when asked for (the scene set to the frame,
    its evaluated mesh checked by the core): a clip streams through the core a chunk at a time.
    Adds its seconds to ``timings["evaluate"]`` and reports each read to ``progress``."""

    def __init__(self, context, obj, frames: list[int], role: str, timings: dict, progress):
        self.context, self.obj, self.frames, self.role = context, obj, frames, role
        self.timings, self.progress, self.reads = timings, progress, 0
        self.foreign = not is_body_count(len(obj.data.vertices))  # read as world vertices

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, k: int):
        t0 = time.perf_counter()
        f = self.frames[k]
        scene = self.context.scene
        if scene.frame_current != f:
            scene.frame_set(f)
        dg = self.context.evaluated_depsgraph_get()
        read = world_vertices if self.foreign else read_body
        out = read(self.obj, dg, f"{self.role} (frame {f})")
        self.timings["evaluate"] += time.perf_counter() - t0
        self.reads += 1
        self.progress.update("reading frames", min(self.reads, len(self.frames)))
        return out
