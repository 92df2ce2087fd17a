# SPDX-License-Identifier: GPL-3.0-or-later
"""Scene building from plain arrays: body objects on the template and shape-key animations. Used by
the demo, the Blender benchmark and the tests."""

from __future__ import annotations

from typing import TYPE_CHECKING

import bpy

from .outputs import key_shape_frames

if TYPE_CHECKING:
    import numpy as np


def body_object(
    name: str, verts: np.ndarray, faces: np.ndarray, location=(0.0, 0.0, 0.0), collection=None
):
    """A mesh object from (V, 3) object-space vertices and (F, 3) triangles, smooth shaded."""
    import numpy as np

    me = bpy.data.meshes.new(name)
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", np.asarray(verts, dtype=np.float32).ravel())
    f = np.asarray(faces, dtype=np.int32)
    me.loops.add(f.size)
    me.loops.foreach_set("vertex_index", f.ravel())
    me.polygons.add(len(f))
    me.polygons.foreach_set("loop_start", np.arange(0, f.size, 3, dtype=np.int32))
    me.polygons.foreach_set("loop_total", np.full(len(f), 3, dtype=np.int32))
    me.polygons.foreach_set("use_smooth", np.ones(len(f), dtype=bool))
    me.update()
    me.validate()
    obj = bpy.data.objects.new(name, me)
    obj.location = location
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def animate_with_shape_keys(obj, frames_local: np.ndarray, start: int = 1) -> None:
    """Play (T, V, 3) object-space frames on ``obj`` from frame ``start``: a shape key per frame."""
    import numpy as np

    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    names, keyed = [], []
    for k, verts in enumerate(frames_local):
        kb = obj.shape_key_add(name=f"frame {start + k}", from_mix=False)
        kb.data.foreach_set("co", np.asarray(verts, dtype=np.float32).ravel())
        kb.value = 0.0
        names.append(kb.name)
        keyed.append(start + k)
    key_shape_frames(obj, names, keyed)
