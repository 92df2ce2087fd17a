"""The CLI never loses an input and writes all or nothing (issue 16's cases 1, 4 and 11)."""

import subprocess
import sys

from nit_addon import write_mesh


def nit(*args):
    return subprocess.run(
        [sys.executable, "-m", "nit_addon", *map(str, args)], capture_output=True, text=True
    )


def test_an_output_that_is_an_input_is_refused_before_any_work(samples, tmp_path):
    pose, ident = tmp_path / "pose.obj", tmp_path / "ident.obj"
    write_mesh(pose, samples["walk"][2])
    write_mesh(ident, samples["rest"]["Bruno"])
    before = pose.read_bytes(), ident.read_bytes()
    for target in (pose, ident, tmp_path / "." / "pose.obj"):
        r = nit("transfer", "--pose", pose, "--identity", ident, "-o", target, "--prior")
        assert r.returncode == 2 and "is one of the inputs" in r.stderr, r.stderr
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(2):
        write_mesh(frames / f"f{k}.obj", samples["walk"][k])
    saved = [p.read_bytes() for p in sorted(frames.iterdir())]
    r = nit(
        "retarget",
        "--pose",
        frames / "*.obj",
        "--identity",
        ident,
        "-o",
        frames,
        "--finetune",
        "none",
    )
    assert r.returncode == 2 and "is one of the inputs" in r.stderr, r.stderr
    assert (pose.read_bytes(), ident.read_bytes()) == before
    assert [p.read_bytes() for p in sorted(frames.iterdir())] == saved


def test_an_output_that_cannot_be_written_is_refused_before_any_work(samples, tmp_path):
    pose = tmp_path / "pose.obj"
    write_mesh(pose, samples["walk"][2])
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the output folder would go")
    r = nit("transfer", "--pose", pose, "--identity", pose, "-o", blocker / "out.obj", "--prior")
    assert r.returncode == 2 and "cannot write in" in r.stderr and "Traceback" not in r.stderr
    r = nit("retarget", "--pose", pose, "--identity", pose, "-o", blocker / "out")
    assert r.returncode == 2 and "cannot write in" in r.stderr and "Traceback" not in r.stderr


def test_a_retarget_that_fails_while_writing_leaves_no_frame(samples, tmp_path):
    frames, out = tmp_path / "frames", tmp_path / "out"
    frames.mkdir()
    for k in range(3):
        write_mesh(frames / f"f{k}.obj", samples["walk"][k])
    write_mesh(tmp_path / "ident.obj", samples["rest"]["Chloe"])
    (out / "f1.obj").mkdir(parents=True)  # a folder where frame 1 should go
    r = nit(
        "retarget",
        "--pose",
        frames / "*.obj",
        "--identity",
        tmp_path / "ident.obj",
        "-o",
        out,
        "--finetune",
        "none",
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr and "is a folder" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["f1.obj"]  # nothing else written
