import numpy as np
import pytest

from nit_addon import WEIGHTS_PATH, load_model, model_card, transfer
from nit_addon.geometry import mean_vertex_error_mm

pytestmark = pytest.mark.slow


def test_shipped_weights_load_with_a_complete_model_card():
    model = load_model()
    card = model_card()
    assert WEIGHTS_PATH.stat().st_size < 5_000_000
    assert {"data", "config", "training", "metrics"} <= set(card)
    # the tiny dataset's seed is 7
    assert card["data"]["seed"] != 7 and card["training"]["steps"] > 1000
    assert model.config.base == card["config"]["model"]["base"]


def test_shipped_network_beats_copying_the_source_on_unseen_bodies(tiny_dataset):
    """The tiny dataset's bodies were never seen in training (another seed)."""
    ds = tiny_dataset
    model = load_model()
    a, b = ds.meta["test_identities"]
    for p in ds.meta["test_poses"] + [2]:
        src, ident, truth = (
            np.asarray(ds.vertices[ds.find(i, q)]) for i, q in ((a, p), (b, 0), (b, p))
        )
        err = mean_vertex_error_mm(
            transfer(src, ident, finetune_steps=0, model=model, refine=False), truth
        )
        assert err < 0.5 * mean_vertex_error_mm(src, truth)
        assert err < 40


def test_refinement_beats_the_network_alone_on_unseen_bodies(tiny_dataset):
    """The consensus of its answers against the direct answer, both ways round, every pose. (On
    these 8 cases the gain was 5.1% before the rig route, against 15% on the 40 pose-test
    triplets: in the one random pose the direct answer is 25 mm off, and the gate, which only sees
    that the routes disagree, gives the better cycle less weight.)"""
    ds = tiny_dataset
    model = load_model()
    a, b = ds.meta["test_identities"]
    errs = {False: [], True: []}
    for s_id, t_id in ((a, b), (b, a)):
        for p in range(1, len(ds.meta["poses"])):
            src, ident, truth = (
                np.asarray(ds.vertices[ds.find(i, q)]) for i, q in ((s_id, p), (t_id, 0), (t_id, p))
            )
            for refine in errs:
                out = transfer(src, ident, finetune_steps=0, model=model, refine=refine)
                errs[refine].append(mean_vertex_error_mm(out, truth))
    assert np.mean(errs[True]) < 0.95 * np.mean(errs[False])
