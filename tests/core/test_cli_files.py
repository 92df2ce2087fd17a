"""The CLI on a plain install (no tqdm, matplotlib or anny) and the files it writes: a copy of the
identity's file with the result's vertices (its UVs, materials and normals policy kept)."""

import subprocess
import sys

import numpy as np

from nit_addon import load_template, read_mesh, write_mesh

BLOCKED = "import sys\nfor m in ('tqdm', 'matplotlib', 'anny'):\n    sys.modules[m] = None\n"


def plain_nit(*args):
    """`nit ARGS` in an interpreter where the train extra's packages cannot be imported."""
    script = BLOCKED + f"from nit_addon.cli import main\nsys.exit(main({[str(a) for a in args]!r}))"
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)


def uv_obj(path, verts, faces):
    """An OBJ with a material library, UVs that split at a seam (more vt than v), normals and
    groups: what an artist's export looks like."""
    lines = ["# exported", "mtllib skin.mtl", "o Body"]
    lines += ["v {:.6f} {:.6f} {:.6f}".format(*v) for v in verts]
    rng = np.random.default_rng(0)
    lines += ["vt {:.4f} {:.4f}".format(*uv) for uv in rng.random((len(verts) + 7, 2))]
    lines += ["vn 0 0 1"] * len(verts)
    lines += ["usemtl skin", "s 1"]
    for k, f in enumerate(faces):
        t = [i + 1 if k % 50 else len(verts) + 1 + (k // 50) % 7 for i in f]  # some seams
        lines.append("f " + " ".join(f"{i + 1}/{u}/{i + 1}" for i, u in zip(f, t, strict=True)))
    path.write_text("\n".join(lines) + "\n")
    (path.parent / "skin.mtl").write_text("newmtl skin\nKd 0.8 0.6 0.5\n")


def test_retarget_on_a_plain_install_keeps_the_identity_file(samples, tmp_path):
    t = load_template()
    (tmp_path / "frames").mkdir()
    for k in range(3):
        write_mesh(tmp_path / "frames" / f"f{k}.obj", samples["walk"][k])
    uv_obj(tmp_path / "ident.obj", samples["rest"]["Bruno"], t.faces)
    out = tmp_path / "out"
    r = plain_nit(
        "retarget",
        "--pose",
        tmp_path / "frames" / "*.obj",
        "--identity",
        tmp_path / "ident.obj",
        "-o",
        out,
        "--finetune",
        "none",
    )
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    src = (tmp_path / "ident.obj").read_text().splitlines()
    got = (out / "f1.obj").read_text().splitlines()
    keep = ("vt ", "f ", "mtllib", "usemtl", "s ", "o ", "#")
    assert [ln for ln in got if ln.startswith(keep)] == [ln for ln in src if ln.startswith(keep)]
    assert (out / "skin.mtl").exists()
    verts, _ = read_mesh(out / "f1.obj")
    assert verts.shape == (13718, 3) and np.abs(verts - samples["rest"]["Bruno"]).max() > 0.01
    normals = np.array([ln.split()[1:] for ln in got if ln.startswith("vn ")], dtype=float)
    assert len(normals) == 13718 and np.allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-4)


def test_a_ply_identity_keeps_its_vertex_uvs(samples, tmp_path):
    import trimesh

    t = load_template()
    mesh = trimesh.Trimesh(samples["rest"]["Chloe"], t.faces, process=False)
    mesh.visual = trimesh.visual.TextureVisuals(uv=np.random.default_rng(1).random((13718, 2)))
    (tmp_path / "ident.ply").write_bytes(mesh.export(file_type="ply"))
    write_mesh(tmp_path / "pose.ply", samples["walk"][4])
    r = plain_nit(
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
    got = trimesh.load(tmp_path / "out.ply", process=False, maintain_order=True, force="mesh")
    assert np.allclose(got.visual.uv, mesh.visual.uv) and np.array_equal(got.faces, t.faces)


def test_an_offline_command_says_up_front_which_extra_it_needs(tmp_path):
    r = plain_nit("demo", "-o", tmp_path / "demo.png")
    assert r.returncode == 2 and "needs matplotlib" in r.stderr and "nit-addon[train]" in r.stderr
    assert "Traceback" not in r.stderr and not list(tmp_path.iterdir())
