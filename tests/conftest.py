import os
from pathlib import Path

import pytest

from nit_addon.template import load_template


@pytest.fixture(scope="session")
def template():
    return load_template()


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A small real ExtAnny, generated once per test session with anny (slow on a cold anny
    cache)."""
    pytest.importorskip("anny")
    from nit_addon.lab.dataset import load_dataset, make_dataset

    out = tmp_path_factory.mktemp("extanny") / "tiny"
    make_dataset(
        out,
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
    return load_dataset(out)


ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("PYTHONUNBUFFERED", "1")


@pytest.fixture(scope="session")
def tiny_model(tiny_dataset, tmp_path_factory):
    """A network trained for a few steps on the tiny dataset (its offsets are no longer zero), saved
    and loaded back through the safetensors path the shipped weights use."""
    import torch

    from nit_addon import load_model, new_model, save_model
    from nit_addon.lab.train import TrainConfig, train

    run = tmp_path_factory.mktemp("run")
    train(
        TrainConfig(dataset=str(tiny_dataset.path), batch_size=4, max_steps=4, lr=1e-2),
        run,
        progress=False,
    )
    model = new_model()
    model.load_state_dict(torch.load(run / "checkpoint.pt", weights_only=True)["model"])
    path = save_model(model, run / "weights.safetensors", card={"note": "test"})
    return load_model(path), path
