"""Helpers of the bpy wheel's tests: bodies from arrays (the extension's own scene kit) and the
evaluated world-space mesh of an object."""

from __future__ import annotations

from importlib import import_module
from pathlib import Path

import bpy
import numpy as np

ADDON = "bl_ext.user_default.nit"
ROOT = Path(__file__).resolve().parents[2]


def body(addon, name, verts, faces, location=(0.0, 0.0, 0.0)):
    return import_module(f"{ADDON}.blender.scene").body_object(name, verts, faces, location)


def evaluated_world(obj) -> np.ndarray:
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    m = np.array(ev.matrix_world, dtype=np.float64)
    return co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
