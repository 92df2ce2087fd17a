"""Nothing lost in Blender (issue 16's cases 2, 3, 4 and 8): real processes baking at once and
killed mid-bake, cache folders that cannot be written, sheared parents."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kit import ADDON, ROOT, body, evaluated_world  # noqa: E402

BAKE = """
import os, sys, time
sys.path.insert(0, {root!r})
import bpy
from nit_batch import ensure_operators
bpy.ops.wm.open_mainfile(filepath={blend!r})
ensure_operators(bpy)
while not os.path.exists({go!r}):
    time.sleep(0.01)
bpy.ops.nit.retarget_animation(pose_object="Walker", identity_object="Bruno", frame_start=1,
    frame_end={end}, finetune="none", output="PC2", method="PRIOR")
mod = bpy.context.view_layer.objects.active.modifiers["NIT cache"]
print("CACHE", bpy.path.abspath(mod.filepath))
"""


def shot(addon, core, tmp_path, frames: int = 4):
    """A saved .blend: a walker keyed by shape keys over ``frames`` frames, and Bruno."""
    _, s, t = core
    bpy.ops.wm.read_homefile(use_empty=True)
    walker = body(addon, "Walker", s["walk"][0], t.faces)
    walker.shape_key_add(name="Basis", from_mix=False)
    for k in range(frames):
        kb = walker.shape_key_add(name=f"f{k}", from_mix=False)
        kb.data.foreach_set("co", s["walk"][k % len(s["walk"])].ravel())
        for f, v in ((k, 0.0), (k + 1, 1.0), (k + 2, 0.0)):
            kb.value = v
            kb.keyframe_insert("value", frame=f)
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces, location=(1.0, 0.0, 0.0))
    path = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def _env(tmp_path):
    return dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))


def test_two_instances_baking_one_name_never_share_a_cache(addon, core, tmp_path):
    blend, go = shot(addon, core, tmp_path), tmp_path / "go"
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                BAKE.format(root=str(ROOT), blend=str(blend), go=str(go), end=n),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(tmp_path),
        )
        for n in (3, 4)
    ]
    time.sleep(3.0)  # both have opened the file and wait
    go.write_text("go")
    outs = [p.communicate(timeout=300) for p in procs]
    paths = []
    for (out, err), p in zip(outs, procs, strict=True):
        assert p.returncode == 0, err[-3000:]
        paths.append(next(ln.split(" ", 1)[1] for ln in out.splitlines() if ln.startswith("CACHE")))
    assert paths[0] != paths[1]
    for path, n in zip(paths, (3, 4), strict=True):  # each holds its own bake
        assert os.path.getsize(path) == 32 + n * 13718 * 12


def test_a_cache_name_is_taken_the_moment_it_is_chosen(addon, core, tmp_path):
    """The race behind two instances' collision, without the timing: a name, once chosen, is no
    longer free, even before the cache is written."""
    from importlib import import_module

    outputs = import_module(f"{ADDON}.blender.outputs")
    bpy.ops.wm.open_mainfile(filepath=str(shot(addon, core, tmp_path)))
    first, second = (outputs.reserve_pc2("Bruno in Walker") for _ in range(2))
    assert first != second and os.path.exists(first) and os.path.exists(second)


def test_a_batch_overwrite_killed_mid_bake_leaves_the_old_file(addon, core, tmp_path):
    blend = shot(addon, core, tmp_path, frames=24)
    out = tmp_path / "out.blend"
    base = [
        sys.executable,
        str(ROOT / "nit_batch.py"),
        str(blend),
        "--pose-object",
        "Walker",
        "--identity-object",
        "Bruno",
        "-o",
        str(out),
    ]
    r = subprocess.run(
        [*base, "--frames", "1-3", "--method", "PRIOR"],
        capture_output=True,
        text=True,
        timeout=300,
        env=_env(tmp_path),
    )
    assert r.returncode == 0, r.stderr
    good = out.read_bytes()
    killed = subprocess.Popen(
        [*base, "--frames", "1-24", "--output-mode", "PC2", "--overwrite"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(tmp_path),
    )
    for line in killed.stdout:  # wait until the bake runs, then kill it
        if "NIT retarget:" in line:
            break
    killed.send_signal(signal.SIGKILL)
    killed.wait(timeout=60)
    assert out.read_bytes() == good
    failing = subprocess.run(
        [*base[:6], "Nobody", *base[7:], "--frames", "1-3", "--overwrite"],
        capture_output=True,
        text=True,
        timeout=300,
        env=_env(tmp_path),
    )
    assert failing.returncode == 1 and out.read_bytes() == good
    assert not [p for p in tmp_path.iterdir() if "backup" in p.name or ".tmp-" in p.name]


def test_a_cache_folder_that_cannot_be_written_is_known_before_the_bake(addon, core, tmp_path):
    blend = shot(addon, core, tmp_path)
    (tmp_path / "shot_nit").write_text("a file where the cache folder would go")
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    before = set(bpy.data.objects.keys())
    with pytest.raises(RuntimeError, match="cannot go in"):
        bpy.ops.nit.retarget_animation(
            pose_object="Walker",
            identity_object="Bruno",
            frame_start=1,
            frame_end=4,
            output="PC2",
            method="PRIOR",
        )
    assert set(bpy.data.objects.keys()) == before
    scene = bpy.context.scene
    r = bpy.ops.nit.retarget_animation(
        pose_object="Walker",
        identity_object="Bruno",
        frame_start=1,
        frame_end=251,
        output="AUTO",
        method="PRIOR",
    )
    assert r == {"FINISHED"} and scene.frame_current == 1
    result = bpy.data.objects["Bruno in Walker (prior)"]
    assert result["nit_output"] == "SHAPE_KEYS" and len(result.data.shape_keys.key_blocks) == 252


def test_a_sheared_parent_gives_the_cores_answer(scene, addon, core):
    nit, s, t = core
    parent = bpy.data.objects.new("Squash", None)
    scene.collection.objects.link(parent)
    parent.scale = (1.4, 1.0, 0.8)
    pose = body(addon, "Ada", s["walk"][3] * np.float32([1 / 1.4, 1.0, 1 / 0.8]), t.faces)
    pose.parent = parent
    pose.rotation_euler = (0.0, 0.0, np.radians(30.0))  # turned under a non-uniform scale: shear
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces, location=(-1.0, 0.0, 0.0))
    bpy.context.view_layer.update()
    world = evaluated_world(pose)
    r = bpy.ops.nit.transfer_identity(pose_object="Ada", identity_object="Bruno", finetune_steps=0)
    assert r == {"FINISHED"}
    want = nit.transfer(world.astype(np.float32), s["rest"]["Bruno"], finetune_steps=0)
    result = bpy.data.objects["Bruno in Ada"]
    assert np.abs(evaluated_world(result) - want).max() < 1e-4
    m = np.array(result.matrix_world)[:3, :3]
    gram = m.T @ m  # no shear: the columns are orthogonal
    assert np.abs(gram - np.diag(np.diag(gram))).max() < 1e-6


def test_bad_bodies_in_the_scene_are_refused_in_one_line_or_read_as_they_show(scene, addon, core):
    """A vertex merged onto its neighbour (count unchanged) is refused with how many triangles it
    spoils, making nothing; a pose source with a scale of -1 gives a result that is not inside
    out."""
    nit, s, t = core
    pose = body(addon, "Ada", s["walk"][3], t.faces)
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces, location=(-1.0, 0.0, 0.0))
    broken = body(addon, "Broken", s["rest"]["Chloe"], t.faces, location=(1.0, 0.0, 0.0))
    i, j = t.faces[10, :2]
    broken.data.vertices[i].co = broken.data.vertices[j].co
    before = set(bpy.data.objects.keys())
    with pytest.raises(RuntimeError, match=r"\d+ degenerate triangles"):
        bpy.ops.nit.transfer_identity(pose_object="Ada", identity_object="Broken", method="PRIOR")
    assert set(bpy.data.objects.keys()) == before
    pose.scale = (-1.0, 1.0, 1.0)
    r = bpy.ops.nit.transfer_identity(pose_object="Ada", identity_object="Bruno", method="PRIOR")
    assert r == {"FINISHED"}
    got = evaluated_world(bpy.data.objects["Bruno in Ada (prior)"])
    want = nit.prior_transfer(evaluated_world(pose).astype(np.float32), s["rest"]["Bruno"])
    assert np.abs(got - want).max() < 1e-4
    f = t.faces[t.components[t.faces[:, 0]] == 0]
    a, b, c = (got[f[:, k]] for k in range(3))
    assert np.einsum("ij,ij->", a, np.cross(b, c)) > 0  # not inside out
