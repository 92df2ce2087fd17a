"""The core's front door: what it offers, what it needs, and that the adapters use nothing else."""

from __future__ import annotations

import ast
import inspect
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import nit_addon as nit

ROOT = Path(__file__).resolve().parents[2]
ADAPTERS = [
    *sorted((ROOT / "operators").glob("*.py")),
    *sorted((ROOT / "panels").glob("*.py")),
    *sorted((ROOT / "blender").glob("*.py")),
    ROOT / "__init__.py",
    ROOT / "nit_batch.py",
    ROOT / "nit_demo.py",
]


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, names) of every import in a file, relative ones with their dots."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            out.append(("." * node.level + (node.module or ""), [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
    return out


def _dynamic_imports(path: Path) -> list[str]:
    """Calls that import a module by name at run time (import_module, __import__)."""
    calls = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in ("import_module", "__import__"):
                calls.append(ast.unparse(node))
    return calls


def test_the_adapters_reach_the_core_only_through_its_front_door():
    for path in ADAPTERS:
        assert not _dynamic_imports(path), f"{path.relative_to(ROOT)}: {_dynamic_imports(path)}"
        for module, names in _imports(path):
            where = f"{path.relative_to(ROOT)} imports {module} {names}"
            assert not module.lstrip(".").startswith("nit_addon."), where
            if module.endswith("nit_addon"):  # from nit_addon import X: X must be a door name
                assert set(names) <= set(nit.__all__), where


def test_run_time_modules_never_import_the_offline_tools():
    for path in sorted((ROOT / "nit_addon").glob("*.py")):
        for module, _ in _imports(path):
            if path.name == "cli.py" and module in (".lab.commands", "tqdm"):
                continue  # guarded: the offline commands and a progress bar, where installed
            assert "lab" not in module.split("."), f"{path.name} imports {module}"
            assert module.split(".")[0] not in {"anny", "matplotlib", "tqdm", "bpy"}, path.name


def test_no_public_function_takes_a_private_keyword():
    for name in nit.__all__:
        obj = getattr(nit, name)
        if inspect.isfunction(obj):
            private = [p for p in inspect.signature(obj).parameters if p.startswith("_")]
            assert not private, f"{name} takes {private}"


def test_a_network_transfer_needs_none_of_the_offline_tools():
    """A fresh interpreter where anny, matplotlib, tqdm and bpy cannot be imported transfers with
    the shipped weights and gets the same body as here."""
    s = nit.load_samples()
    want = nit.transfer(s["walk"][3], s["rest"]["Bruno"], finetune_steps=0, refine=False)
    script = f"""
import sys
for name in ("anny", "matplotlib", "tqdm", "bpy"):
    sys.modules[name] = None
sys.path.insert(0, {str(ROOT)!r})
import numpy as np
import pytest
import nit_addon
s = nit_addon.load_samples()
out = nit_addon.transfer(s["walk"][3], s["rest"]["Bruno"], finetune_steps=0, refine=False)
sys.stdout.buffer.write(out.tobytes())
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=300)
    assert r.returncode == 0, r.stderr.decode()[-3000:]
    got = np.frombuffer(r.stdout, dtype=np.float32).reshape(want.shape)
    assert np.array_equal(got, want)


def test_prior_transfer_factorises_a_repeated_identity_once():
    from nit_addon import api

    s = nit.load_samples()
    ident = s["rest"]["Chloe"] + np.float32(0.25)  # an identity no other test uses
    first = nit.prior_transfer(s["walk"][0], ident)
    cached = len(api._PRIORS)
    entry = api._prior(nit.body(ident))
    again = nit.prior_transfer(s["walk"][0], ident)
    assert len(api._PRIORS) == cached and api._prior(nit.body(ident)) is entry
    assert np.array_equal(first, again)


def test_the_sequence_iterator_yields_progress_then_frames():
    s = nit.load_samples()
    events = list(
        nit.iter_transfer_sequence(
            s["walk"][:5], s["rest"]["Bruno"], finetune="identity", finetune_steps=3, chunk=2
        )
    )
    progress = [e for e in events if isinstance(e, nit.Progress)]
    frames = [e for e in events if isinstance(e, nit.Frames)]
    assert [(p.stage, p.done, p.total) for p in progress] == [
        ("fine-tune", k, 3) for k in (1, 2, 3)
    ]
    assert events[: len(progress)] == progress  # the fine-tune comes before any frame
    assert [f.start for f in frames] == [0, 2, 4]
    assert [len(f.vertices) for f in frames] == [2, 2, 1]
    whole = nit.transfer_sequence(
        s["walk"][:5], s["rest"]["Bruno"], finetune="identity", finetune_steps=3, chunk=2
    )
    assert np.array_equal(np.concatenate([f.vertices for f in frames]), whole)


def test_the_prior_method_behind_transfer_is_prior_transfer():
    s = nit.load_samples()
    a = nit.transfer(s["walk"][2], s["rest"]["Bruno"], method="prior")
    assert np.array_equal(a, nit.prior_transfer(s["walk"][2], s["rest"]["Bruno"]))
    seq = nit.transfer_sequence(s["walk"][:3], s["rest"]["Bruno"], method="prior")
    first = nit.transfer(s["walk"][0], s["rest"]["Bruno"], method="prior")
    assert np.array_equal(seq[0], first)
    # later frames of the (planted) walk are moved over the floor to hold a planted foot: the
    # same body, shifted horizontally as a whole
    d = seq[2].astype(np.float64) - a
    assert np.abs(d[:, 2]).max() < 1e-6
    assert np.abs(d[:, :2] - d[0, :2]).max() < 1e-5 and np.abs(d[0, :2]).max() > 1e-3


def test_a_body_is_checked_once_and_passes_through():
    s = nit.load_samples()
    b = nit.body(s["rest"]["Ada"], "identity 'Ada'")
    assert nit.body(b) is b
    assert b.vertices.dtype == np.float32 and b.vertices.shape == (13718, 3)
    assert np.array_equal(
        nit.prior_transfer(s["walk"][1], b), nit.prior_transfer(s["walk"][1], s["rest"]["Ada"])
    )


def test_an_identity_given_again_is_not_checked_again_but_a_changed_one_is(samples):
    """An identity is remembered by its values: the same values give the same Body (its checks and
    derived work are not done again), while an array changed in place after a transfer is read
    anew, so a NaN put into it is still refused."""
    from nit_addon.validate import body

    ident = samples["rest"]["Chloe"].astype(np.float64)
    first = body(ident, "identity target", remember=True)
    assert body(ident.copy(), "identity target", remember=True) is first
    assert body(ident, "identity target") is not first  # without remember: checked each time
    assert body(ident, "another name", remember=True) is not first  # messages name the caller's
    before = nit.transfer(samples["walk"][2], ident, refine=False)
    ident[5000, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        nit.transfer(samples["walk"][2], ident, refine=False)
    ident[5000, 2] = samples["rest"]["Chloe"][5000, 2]
    assert first.given is not ident  # it keeps its own copy, unchanged by the caller's edits
    assert np.array_equal(nit.transfer(samples["walk"][2], ident, refine=False), before)


def test_feet_on_the_floor_by_default_or_pelvis_on_pelvis(samples):
    """ground="contact" (the default) puts the result's lowest point at the source's, so a
    shorter or taller identity neither sinks nor floats; "pelvis" is the method's own placement;
    the two differ by a vertical move alone, for every method and along a clip."""
    walk, ident = samples["walk"], samples["rest"]["Chloe"]
    for kw in ({"method": "prior"}, {"finetune_steps": 0, "refine": False}):
        feet = nit.transfer(walk[3], ident, **kw)
        pelvis = nit.transfer(walk[3], ident, ground="pelvis", **kw)
        assert abs(feet[:, 2].min() - walk[3][:, 2].min()) < 1e-5
        move = feet - pelvis
        assert np.abs(move[:, :2]).max() < 1e-5 and np.ptp(move[:, 2]) < 1e-5
    clip = nit.transfer_sequence(walk[:6], ident, finetune="none")
    assert np.abs(clip[:, :, 2].min(axis=1) - walk[:6, :, 2].min(axis=1)).max() < 1e-5
    with pytest.raises(ValueError, match="ground must be one of"):
        nit.transfer(walk[0], ident, ground="hips")


def test_a_result_stands_where_the_source_stands_turned_as_it_is(samples):
    """``Stance`` puts a roughly placed result where posing puts a body: Ada's walk frame moved 25
    mm and tipped 2 degrees comes back to the frame within 3 mm (the rest is her build against
    the neutral body's), wherever the source stands and however it is turned about Z; an identity
    given posed is moved, never turned."""
    from nit_addon.placement import Stance, rot_z

    ada, walk = samples["rest"]["Ada"], samples["walk"].astype(np.float64)
    stance = Stance(ada)
    a = np.radians(2.0)
    tip = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    rng = np.random.default_rng(0)
    for k in (0, 7, 15):
        src = walk[k]
        off = (src - src.mean(0)) @ tip.T + src.mean(0) + [0.004, -0.012, 0.02]
        assert np.linalg.norm(off - src, axis=1).mean() > 0.025
        back = stance.place(off, src)
        assert np.linalg.norm(back - src, axis=1).mean() < 0.003
        turn, shift = rot_z(rng.uniform(-np.pi, np.pi)), rng.normal(size=3)
        moved = stance.place(off @ turn.T + shift, src @ turn.T + shift)
        assert np.abs(moved - (back @ turn.T + shift)).max() < 1e-6
    posed = Stance(walk[4])
    assert np.array_equal(posed.turn(off, walk[15]), np.eye(3))
    moved = posed.place(off, walk[15])
    assert np.ptp(moved - off, axis=0).max() < 1e-9  # a translation alone


def test_a_result_is_turned_from_its_sources_build_where_one_is_read(samples):
    """Given the source's build (``skinning.build``), ``Stance`` measures the source's turn from
    it, not from the neutral body: a source that is its build turned comes back turned exactly as
    it is; the few triangles that collapse in a build are left out, so a change of 1e-8 m in it
    changes the turn by less than 1e-6 (with them, by 1.4-2.4e-4 on the samples); a build that is
    not finite falls back to the neutral body; moving and turning the source about Z moves and
    turns the result alike."""
    from nit_addon import skinning
    from nit_addon.placement import Stance, rot_z, to_canonical
    from nit_addon.prior import rotation_from_vector

    turn = rotation_from_vector(np.radians([4.0, -2.0, 30.0]))
    rng = np.random.default_rng(1)
    for name, rest in samples["rest"].items():
        rest = to_canonical(rest.astype(np.float64))[0]
        build, stance = skinning.build(rest), Stance(rest)
        assert np.abs(stance.turn(rest, build @ turn.T, build) - turn).max() < 1e-5, name
        src = samples["walk"][3].astype(np.float64)
        nudged = build + rng.normal(scale=1e-8, size=build.shape)
        assert np.abs(stance.turn(rest, src, build) - stance.turn(rest, src, nudged)).max() < 1e-6
        lost = np.full(build.shape, np.nan)
        assert np.array_equal(stance.turn(rest, src, lost), stance.turn(rest, src))
        # moving the source and turning it about Z moves and turns the result alike
        off = rest @ turn.T + [0.01, 0.02, 0.03]
        about_z, shift = rot_z(rng.uniform(-np.pi, np.pi)), rng.normal(size=3)
        placed = stance.place(off, src, build)
        moved = stance.place(off @ about_z.T + shift, src @ about_z.T + shift, build)
        assert np.abs(moved - (placed @ about_z.T + shift)).max() < 1e-6


def test_a_foot_that_the_source_holds_on_its_floor_stays_held(samples):
    """Ada's walk made one that plants its feet, retargeted onto Chloe (shorter legs): with the
    feet on the floor (the default) each foot that Ada holds still is still on Chloe too, where
    the pelvis placement slides it by the difference of their steps; moving and turning the clip
    moves and turns the result alike."""
    from nit_addon.lab.poses import planted_walk
    from nit_addon.placement import feet, rot_z
    from nit_addon.template import load_template

    walk = samples["walk"].astype(np.float64)
    in_place = walk.copy()
    in_place[:, :, :2] -= load_template().pelvis(walk)[:, None, :2]
    clip = planted_walk(in_place[:12], repeats=2)
    xy, low = feet(clip)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=-1)
    held = (step < 1e-9) & (low[1:] - clip[1:, :, 2].min(1)[:, None] < 0.005)
    assert held.sum() >= 12
    ident = samples["rest"]["Chloe"]

    def slide(ground):
        out = nit.transfer_sequence(clip, ident, method="prior", ground=ground).astype(np.float64)
        return np.linalg.norm(np.diff(feet(out)[0], axis=0), axis=-1)[held], out

    planted, out = slide("contact")
    assert planted.max() < 1e-4
    assert slide("pelvis")[0].mean() > 0.003
    turn, shift = rot_z(2.0), np.array([3.0, -1.0, 0.5])
    moved = nit.transfer_sequence(clip @ turn.T + shift, ident, method="prior")
    assert np.abs(moved - (out @ turn.T + shift)).max() < 1e-4
