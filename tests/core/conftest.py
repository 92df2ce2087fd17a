"""What the core's tests share: the bundled characters and the shipped network (no anny, no bpy)."""

import pytest


@pytest.fixture(scope="session")
def samples():
    """Ada's 24-frame walk and three identities at rest (``nit_addon.load_samples``)."""
    from nit_addon import load_samples

    return load_samples()


@pytest.fixture(scope="session")
def shipped_model(tmp_path_factory):
    """The shipped network, saved with a card and loaded back through the safetensors path that
    any weights file takes: (model, path)."""
    from nit_addon import load_model, save_model

    path = save_model(
        load_model(), tmp_path_factory.mktemp("weights") / "weights.safetensors", {"note": "test"}
    )
    return load_model(path), path
