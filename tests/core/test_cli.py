import subprocess
import sys

import numpy as np

from nit_addon.mesh_io import read_mesh, write_mesh


def nit(*args):
    return subprocess.run(
        [sys.executable, "-m", "nit_addon.cli", *map(str, args)], capture_output=True, text=True
    )


def test_transfer_with_the_prior_keeps_the_file_format_and_order(samples, tmp_path):
    write_mesh(tmp_path / "pose.ply", samples["walk"][3])
    write_mesh(tmp_path / "ident.ply", samples["rest"]["Bruno"])
    r = nit(
        "transfer",
        "--pose",
        tmp_path / "pose.ply",
        "--identity",
        tmp_path / "ident.ply",
        "-o",
        tmp_path / "out.ply",
        "--prior",
    )
    assert r.returncode == 0, r.stderr
    out, faces = read_mesh(tmp_path / "out.ply")
    from nit_addon import prior_transfer

    expected = prior_transfer(samples["walk"][3], samples["rest"]["Bruno"])
    assert np.abs(out - expected).max() < 1e-5 and len(faces) == 27420


def test_transfer_refuses_a_foreign_mesh_without_a_traceback(template, tmp_path):
    write_mesh(tmp_path / "cube.obj", np.eye(3, dtype=np.float32) * 0.5, np.array([[0, 1, 2]]))
    write_mesh(tmp_path / "ident.obj", template.neutral)
    r = nit(
        "transfer",
        "--pose",
        tmp_path / "cube.obj",
        "--identity",
        tmp_path / "ident.obj",
        "-o",
        tmp_path / "out.obj",
        "--prior",
    )
    assert r.returncode == 2
    assert "3 vertices" in r.stderr and "13718" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out.obj").exists()


def test_retarget_writes_every_frame(samples, shipped_model, tmp_path):
    _, weights = shipped_model
    (tmp_path / "frames").mkdir()
    for k, p in enumerate((1, 2, 3)):
        write_mesh(tmp_path / "frames" / f"f{k:03d}.obj", samples["walk"][p])
    write_mesh(tmp_path / "ident.obj", samples["rest"]["Bruno"])
    r = nit(
        "retarget",
        "--pose",
        tmp_path / "frames" / "*.obj",
        "--identity",
        tmp_path / "ident.obj",
        "-o",
        tmp_path / "out",
        "--finetune",
        "none",
        "--weights",
        weights,
    )
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "f000.obj",
        "f001.obj",
        "f002.obj",
    ]


def test_corrupt_weights_are_reported(samples, tmp_path):
    write_mesh(tmp_path / "pose.obj", samples["walk"][3])
    (tmp_path / "bad.safetensors").write_bytes(b"garbage" * 100)
    r = nit(
        "transfer",
        "--pose",
        tmp_path / "pose.obj",
        "--identity",
        tmp_path / "pose.obj",
        "-o",
        tmp_path / "out.obj",
        "--weights",
        tmp_path / "bad.safetensors",
    )
    assert r.returncode == 2 and "not a readable safetensors" in r.stderr
    assert not (tmp_path / "out.obj").exists()
