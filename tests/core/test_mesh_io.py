import numpy as np
import pytest

from nit_addon.mesh_io import TopologyError, read_mesh, read_template_mesh, write_mesh
from nit_addon.validate import as_body


@pytest.mark.parametrize("suffix", [".obj", ".ply"])
def test_round_trip_keeps_vertex_order(template, tmp_path, suffix):
    rng = np.random.default_rng(0)
    v = template.neutral + rng.normal(scale=0.001, size=template.neutral.shape).astype(np.float32)
    path = write_mesh(tmp_path / f"body{suffix}", v)
    back, faces = read_mesh(path)
    assert back.shape == v.shape
    assert np.abs(back - v).max() < 1e-6
    assert (faces == template.faces).all()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_wrong_vertex_count_names_both_counts(template, tmp_path):
    faces = template.faces[(template.faces < 5000).all(axis=1)]
    path = write_mesh(tmp_path / "half.obj", template.neutral[:5000], faces)
    with pytest.raises(TopologyError, match=r"5000 vertices.*13718.*19158"):
        read_template_mesh(path)


def test_makehuman_base_mesh_is_mapped_to_the_template(template):
    base = np.zeros((19158, 3), dtype=np.float32)  # helpers at the origin
    base[template.base_mesh_vertex_indices] = template.neutral
    assert np.array_equal(as_body(base), template.neutral)


def test_unsupported_format_is_refused(template, tmp_path):
    with pytest.raises(ValueError, match="unsupported mesh format"):
        write_mesh(tmp_path / "body.stl", template.neutral)


def test_files_written_whole_get_the_usual_permissions(tmp_path):
    """A new file gets what open() would give it (0666 less the umask), a replaced one keeps its
    own, whichever writer made it (safetensors makes its files readable by their owner alone)."""
    import os

    from nit_addon import new_model, save_model

    mask = os.umask(0o022)
    os.umask(mask)
    new = save_model(new_model(), tmp_path / "new.safetensors")
    assert os.stat(new).st_mode & 0o777 == 0o666 & ~mask
    kept = tmp_path / "kept.safetensors"
    kept.write_bytes(b"")
    os.chmod(kept, 0o640)
    save_model(new_model(), kept)
    assert os.stat(kept).st_mode & 0o777 == 0o640
