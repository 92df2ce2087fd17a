import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from nit_addon.lab.dataset import load_dataset, make_dataset

pytestmark = pytest.mark.slow
FILES = ("vertices.npy", "identity.npy", "pose.npy", "faces.npy", "meta.json")


def test_format(tiny_dataset):
    ds = tiny_dataset
    n_lab, n_weak = 4 * 5, 2 * 3
    assert ds.vertices.shape == (n_lab + n_weak, 13718, 3) and ds.vertices.dtype == np.float32
    assert ds.identity.dtype == np.int32 and ds.pose.dtype == np.int32
    assert ds.faces.shape == (27420, 3)
    assert (ds.pose[:n_lab] >= 0).all() and (ds.pose[n_lab:] == -1).all()  # labelled first
    assert ds.meta["seed"] == 7 and len(ds.meta["identities"]) == 6 and len(ds.meta["poses"]) == 5
    assert np.isfinite(ds.vertices).all()
    heights = np.ptp(ds.vertices[:n_lab:5, :, 2], axis=1)  # identities in the rest pose
    assert (heights > 0.9).all() and (heights < 2.3).all()  # metres, not centimetres


def test_labels_mean_what_they_say(tiny_dataset, template):
    """Same identity -> same rest shape up to pose; same pose label -> same joint angles for all."""
    from nit_addon.geometry import mean_vertex_error_mm

    ds = tiny_dataset
    assert ds.meta["poses"][0]["family"] == "rest"
    for i in range(4):
        assert ds.identity[ds.find(i, 0)] == i
    rest_a, rest_b = ds.vertices[ds.find(0, 0)], ds.vertices[ds.find(1, 0)]
    assert mean_vertex_error_mm(rest_a, rest_b) > 5  # two identities differ
    # pose 0 of identity 0 is anny's own rest body: pelvis-centred A-pose
    assert np.abs(rest_a.mean(axis=0)).max() < 0.2


def test_splits_hold_out_identities_and_poses(tiny_dataset):
    ds = tiny_dataset
    tid, tpose = set(ds.meta["test_identities"]), set(ds.meta["test_poses"])
    train, pose_test, id_test = (ds.split(s) for s in ("train", "pose_test", "id_test"))
    assert len(pose_test) and len(id_test)
    assert not set(train) & (set(pose_test) | set(id_test))
    assert not tid & set(ds.identity[train].tolist())
    assert not tpose & set(ds.pose[train].tolist())
    assert set(ds.identity[pose_test].tolist()) <= tid and set(ds.pose[pose_test].tolist()) <= tpose
    assert set(ds.identity[id_test].tolist()) <= tid and not set(ds.pose[id_test].tolist()) & tpose


def test_out_of_distribution_sets_have_ground_truth(tiny_dataset):
    ext = load_dataset(tiny_dataset.path / "extreme")
    dressed = load_dataset(tiny_dataset.path / "dressed")
    assert ext.vertices.shape == (1 * 2, 13718, 3)  # rest + the one test pose
    assert all(i["kind"] == "extreme" for i in ext.meta["identities"])
    assert all(i["garments"] for i in dressed.meta["identities"])
    assert [p["parent_pose"] for p in dressed.meta["poses"]] == [
        0,
        *tiny_dataset.meta["test_poses"],
    ]


def test_motion_set_holds_gait_cycles_of_the_held_out_identities(tiny_dataset):
    motion = load_dataset(tiny_dataset.path / "motion")
    seqs = motion.meta["sequences"]
    assert [s["family"] for s in seqs] == ["walk", "run"] and all(
        len(s["poses"]) == 4 for s in seqs
    )
    assert motion.meta["parent_identities"] == tiny_dataset.meta["test_identities"]
    rest = motion.vertices[motion.find(0, 0)]
    parent_rest = tiny_dataset.vertices[tiny_dataset.find(motion.meta["parent_identities"][0], 0)]
    assert np.array_equal(rest, parent_rest)  # the same bodies as in the parent set
    walk = np.stack([motion.vertices[motion.find(0, p)] for p in seqs[0]["poses"]])
    assert np.abs(np.diff(walk, axis=0)).max() > 0.05  # the frames move


def test_garments_are_skinned_with_the_body():
    """A dressed body minus the same body undressed is the garment layer, in the rest pose and,
    moved with the skeleton, in any other pose: exact ground truth for the dressed set."""
    from nit_addon.lab import poses as P
    from nit_addon.lab import synth

    body = synth.BodyModel()
    plain = synth.Identity({"weight": 0.7}, {})
    dressed = synth.Identity({"weight": 0.7}, {}, garments=("hat", "skirt"))
    walk = P.family_pose("walk", np.random.default_rng(0), strength=1.0, phase=1.0)
    rest = dict.fromkeys(P.DOFS, 0.0)
    v = body.generate([plain, dressed, plain, dressed], [rest, rest, walk, walk])
    moved_rest = np.linalg.norm(v[1] - v[0], axis=1)
    moved_walk = np.linalg.norm(v[3] - v[2], axis=1)
    # a layer, not the whole body
    assert moved_rest.max() > 0.04 and (moved_rest > 1e-4).mean() < 0.5
    assert np.allclose(moved_rest, moved_walk, atol=0.02)  # same thickness after skinning


def _digest(path):
    return {f: hashlib.sha256((path / f).read_bytes()).hexdigest() for f in FILES}


def test_same_seed_gives_byte_identical_files(tmp_path, tiny_dataset):
    kw = dict(
        identities=4,
        poses=5,
        weak_identities=2,
        weak_poses_per_identity=3,
        seed=7,
        test_identities=2,
        test_poses=1,
        extreme_identities=1,
        dressed_identities=2,
        motion_frames=4,
        progress=False,
    )
    again = make_dataset(tmp_path / "again", **kw)
    assert _digest(again) == _digest(tiny_dataset.path)
    assert _digest(again / "dressed") == _digest(tiny_dataset.path / "dressed")
    other = make_dataset(tmp_path / "other", **(kw | {"seed": 8}))
    assert _digest(other)["vertices.npy"] != _digest(again)["vertices.npy"]


def test_existing_output_is_not_overwritten(tiny_dataset):
    before = _digest(tiny_dataset.path)
    with pytest.raises(FileExistsError, match="already exists"):
        make_dataset(tiny_dataset.path, identities=3, poses=5, progress=False)
    assert _digest(tiny_dataset.path) == before


def test_bad_counts_are_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="test poses"):
        make_dataset(tmp_path / "x", identities=4, poses=2, progress=False)
    assert not list(tmp_path.iterdir())


def test_ctrl_c_leaves_nothing_behind(tmp_path):
    out = tmp_path / "big"
    cmd = [
        sys.executable,
        "-m",
        "nit_addon.cli",
        "make-dataset",
        str(out),
        "--identities",
        "40",
        "--poses",
        "40",
        "--weak-identities",
        "0",
    ]
    # Ctrl-C as a terminal sends it, whatever this run inherited: a run started in the background
    # of a shell without job control ignores SIGINT, Python then keeps it ignored, and the build
    # ran to its end (two CI runs started with "sh -c '...' &")
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 120
    while time.time() < deadline and not any(
        p.name.startswith(".big.tmp") for p in tmp_path.iterdir()
    ):
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "nothing was written" in err
    assert list(tmp_path.iterdir()) == []


def test_cli_reports_errors_without_a_traceback(tiny_dataset):
    env = dict(os.environ)
    r = subprocess.run(
        [sys.executable, "-m", "nit_addon.cli", "make-dataset", str(tiny_dataset.path)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 2
    assert "already exists" in r.stderr and "Traceback" not in r.stderr


def test_preview_draws_a_contact_sheet(tiny_dataset, tmp_path):
    from PIL import Image

    from nit_addon.lab.preview import preview_dataset

    png = preview_dataset(tiny_dataset.path, tmp_path / "sheet.png")
    img = np.asarray(Image.open(png).convert("L"), dtype=float)
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert img.std() > 10  # bodies drawn, not a blank page


def test_meta_records_every_parameter(tiny_dataset):
    meta = json.loads((tiny_dataset.path / "meta.json").read_text())
    assert all("phenotypes" in i and "local_changes" in i for i in meta["identities"])
    assert all(
        len(p["dofs"]) == len(meta["poses"][0]["dofs"]) for p in meta["poses"] + meta["weak_poses"]
    )
    assert meta["generator"].startswith("nit-extanny")


def test_hard_poses_and_wide_identities_are_asked_for_and_recorded(tmp_path):
    """pose_set="mixed" puts hard families among the labelled poses, "hard" only them; a share of
    the identities comes from the wide sampler; meta.json says so."""
    pytest.importorskip("anny")
    from nit_addon.lab import poses as P
    from nit_addon.lab.mpfb_poses import RIGS

    kw = dict(weak_identities=0, extreme_identities=0, dressed_identities=0, motion_frames=0)
    kw |= dict(test_identities=1, test_poses=1, seed=3, progress=False)
    ds = load_dataset(
        make_dataset(tmp_path / "mixed", identities=4, poses=7, pose_set="mixed", **kw)
    )
    fams = [p["family"] for p in ds.meta["poses"]]
    assert any(f in P.HARD_FAMILIES for f in fams) and any(f in P.FAMILIES for f in fams)
    n_hard = 1 + len(P.VALIDATION_FAMILIES) + len(RIGS) + 1
    hard = load_dataset(
        make_dataset(
            tmp_path / "hard",
            identities=4,
            poses=n_hard,
            pose_set="hard",
            wide_identities=0.5,
            **kw | {"test_poses": n_hard - 2},
        )
    )
    fams = [p["family"] for p in hard.meta["poses"]]
    # each validation family once, then MPFB's library exactly as it is, all held out; one random
    # pose left to train on
    assert fams[1 : 1 + len(P.VALIDATION_FAMILIES)] == list(P.VALIDATION_FAMILIES)
    mpfb = hard.meta["poses"][1 + len(P.VALIDATION_FAMILIES) : -1]
    assert [p["family"] for p in mpfb] == ["mpfb_t_pose"] * len(RIGS)
    assert [p["source"] for p in mpfb] == [f"mpfb2/poses/{r}/t-pose.json" for r in RIGS]
    assert fams[-1] == "random" and hard.meta["test_poses"] == list(range(1, n_hard - 1))
    with pytest.raises(ValueError, match="the hard pose set needs at least"):
        make_dataset(tmp_path / "short", identities=4, poses=5, pose_set="hard", **kw)
    assert not (tmp_path / "short").exists()
    kinds = [i["kind"] for i in hard.meta["identities"]]
    assert kinds[:2] == ["wide", "wide"] and "wide" not in kinds[2:]
    assert hard.meta["arguments"]["pose_set"] == "hard"
    assert "girdle" not in hard.meta["arguments"]  # a set without it records what it did before
    assert hard.meta["arguments"]["wide_identities"] == 0.5
    girdled = load_dataset(
        make_dataset(tmp_path / "girdle", identities=4, poses=7, pose_set="mixed", girdle=1.0, **kw)
    )
    assert girdled.meta["arguments"]["girdle"] == 1.0
    assert all("girdle.L.elev" in p["dofs"] for p in girdled.meta["poses"][1:])
    assert "girdle.L.elev" not in girdled.meta["poses"][0]["dofs"]  # the rest pose stays at rest
    with pytest.raises(ValueError, match="girdle is a share"):
        make_dataset(tmp_path / "g", identities=4, poses=7, girdle=1.5, **kw)
    assert "free_turns" not in girdled.meta["arguments"]
    freed = load_dataset(
        make_dataset(
            tmp_path / "free",
            identities=4,
            poses=7,
            pose_set="mixed",
            girdle=1.0,
            free_turns=1.0,
            **kw,
        )
    )
    assert freed.meta["arguments"]["free_turns"] == 1.0
    # a pose that made a body intersect itself was drawn again, and kept its girdle and free turns
    assert freed.meta["rejections"]["rejected_labelled_poses"] > 0
    assert all("ankle.L.yaw" in p["dofs"] for p in freed.meta["poses"][1:])
    assert all("girdle.L.elev" in p["dofs"] for p in freed.meta["poses"][1:])
    assert "ankle.L.yaw" not in freed.meta["poses"][0]["dofs"]
    with pytest.raises(ValueError, match="free_turns is a share"):
        make_dataset(tmp_path / "f", identities=4, poses=7, free_turns=-0.1, **kw)
    with pytest.raises(ValueError, match="unknown pose set 'yoga'"):
        make_dataset(tmp_path / "x", identities=4, poses=5, pose_set="yoga", **kw)
    assert not (tmp_path / "x").exists()


def test_dressed_training_identities_change_only_their_own_bodies(tmp_path):
    """dressed=SHARE puts garments on that share of the labelled identities from a generator of its
    own: the undressed identities' bodies, the poses and the identities' shapes are those of the set
    made without it, and a dressed identity's bodies differ only where its garments are."""
    pytest.importorskip("anny")
    kw = dict(identities=6, poses=4, weak_identities=0, extreme_identities=0, dressed_identities=0)
    kw |= dict(motion_frames=0, test_identities=1, test_poses=1, seed=5, progress=False)
    bare = load_dataset(make_dataset(tmp_path / "bare", **kw))
    worn = load_dataset(make_dataset(tmp_path / "worn", dressed=0.5, **kw))
    assert worn.meta["arguments"]["dressed"] == 0.5 and "dressed" not in bare.meta["arguments"]
    assert worn.meta["poses"] == bare.meta["poses"]
    garments = [i.get("garments", []) for i in worn.meta["identities"]]
    assert any(garments) and not all(garments)
    for k, (a, b) in enumerate(zip(bare.meta["identities"], worn.meta["identities"], strict=True)):
        assert a["phenotypes"] == b["phenotypes"] and a["local_changes"] == b["local_changes"]
        moved = np.abs(bare.vertices[bare.identity == k] - worn.vertices[worn.identity == k])
        if garments[k]:
            assert moved.max() > 0.005 and (moved.max(axis=(0, 2)) < 1e-6).mean() > 0.3
        else:
            assert moved.max() == 0.0
    with pytest.raises(ValueError, match="dressed is a share"):
        make_dataset(tmp_path / "d", dressed=-0.1, **kw)
