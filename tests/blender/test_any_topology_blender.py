"""Issue 14 in the bpy wheel: a character on another mesh topology made in Blender (a decimated
copy of a bundled character, with UVs) is registered once, transferred and retargeted through the
operators; its results keep its vertex count and UVs."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from kit import body, evaluated_world  # noqa: E402


def decimated_copy(addon, name, verts, faces, ratio=0.3):
    obj = body(addon, name, verts, faces)
    bpy.context.view_layer.objects.active = obj
    obj.data.uv_layers.new(name="UVMap")
    mod = obj.modifiers.new("Decimate", "DECIMATE")
    mod.ratio = ratio
    bpy.ops.object.modifier_apply(modifier=mod.name)
    return obj


def test_foreign_identity_through_the_operators(scene, addon, core):
    nit, s, t = core
    ident = decimated_copy(addon, "Lowpoly", s["rest"]["Chloe"], t.faces)
    n = len(ident.data.vertices)
    assert n not in nit.ACCEPTED_VERTEX_COUNTS and n > 2000
    walk = body(addon, "Walker", s["walk"][5], t.faces)
    r = bpy.ops.nit.register_mesh(object_name="Lowpoly")
    assert r == {"FINISHED"}
    assert "nit_registration" in ident.data
    r = bpy.ops.nit.transfer_identity(
        pose_object="Walker", identity_object="Lowpoly", finetune_steps=0, refine=False
    )
    assert r == {"FINISHED"}
    out = bpy.data.objects["Lowpoly in Walker"]
    assert len(out.data.vertices) == n
    assert "UVMap" in out.data.uv_layers
    got = evaluated_world(out)
    # on the walker's floor, in its pose: the decimated mesh's vertices near the template result
    want = nit.transfer(s["walk"][5], s["rest"]["Chloe"], finetune_steps=0, refine=False)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(want).query(got)
    assert np.median(d) < 0.02, np.median(d)
    assert abs(got[:, 2].min() - s["walk"][5][:, 2].min()) < 1e-3
    # retargeted: a shape key per frame on the foreign mesh
    del walk
    r = bpy.ops.nit.retarget_animation(
        pose_object="Walker", identity_object="Lowpoly", frame_start=1, frame_end=2
    )
    assert r == {"FINISHED"}
    anim = bpy.data.objects["Lowpoly in Walker.001"]
    assert len(anim.data.vertices) == n and "UVMap" in anim.data.uv_layers
