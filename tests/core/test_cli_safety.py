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


def test_the_write_probe_leaves_nothing_and_never_takes_a_folder_from_another_process(tmp_path):
    from nit_addon import cannot_write_in

    new = tmp_path / "a" / "b" / "c"
    assert cannot_write_in(new) is None
    assert list(tmp_path.iterdir()) == []  # nothing made, nothing left (no probe folder either)
    (tmp_path / "file").write_text("x")
    assert cannot_write_in(tmp_path / "file" / "out") == "Not a directory"
    assert cannot_write_in(tmp_path / "file") == "Not a directory"
    # another process makes the same new folder while this one probes it: the probe must never
    # remove it (a bake then failed with "No such file or directory" in its own cache folder)
    import threading
    import time

    names = [tmp_path / f"shot_nit{k}" for k in range(300)]
    current, stop, lost = [names[0]], threading.Event(), []

    def probe():
        while not stop.is_set():
            cannot_write_in(current[0])

    prober = threading.Thread(target=probe)
    prober.start()
    try:
        for name in names:
            current[0] = name
            time.sleep(0.001)  # the other asks about it while it is not there yet
            name.mkdir(exist_ok=True)
            time.sleep(0.001)
            if not name.is_dir():
                lost.append(name.name)
    finally:
        stop.set()
        prober.join()
    assert not lost
