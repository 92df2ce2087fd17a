import numpy as np
import pytest

from nit_addon.lab.evaluate import (
    baseline_methods,
    cumulative_plot,
    evaluate,
    markdown_table,
    triplets,
)

pytestmark = pytest.mark.slow


def test_pose_test_triplets_pair_distinct_held_out_identities(tiny_dataset):
    ds = tiny_dataset
    cases = triplets(ds, "pose-test")
    tids, tposes = ds.meta["test_identities"], ds.meta["test_poses"]
    assert len(cases) == len(tids) * (len(tids) - 1) * len(tposes)
    for c in cases:
        assert not np.array_equal(c.source_rest, c.identity)  # source and target differ
        assert c.family == ds.meta["poses"][tposes[0]]["family"]


def test_validation_triplets_share_no_body_with_the_test_sets(tiny_dataset):
    """Training identities in the held-out poses: none of the test identities, and no mesh that the
    train split holds (training never reads them)."""
    ds = tiny_dataset
    tids, tposes = ds.meta["test_identities"], ds.meta["test_poses"]
    cases = triplets(ds, "validation")
    ids = [i for i in range(ds.meta["labelled_identities"]) if i not in tids]
    assert len(cases) == len(ids) * (len(ids) - 1) * len(tposes) > 0
    train = ds.vertices[ds.meta["splits"]["train"]]
    tests = np.concatenate(
        [ds.vertices[[ds.find(i, p) for p in range(len(ds.meta["poses"]))]] for i in tids]
    )
    for c in cases:
        for body in (c.source, c.truth):
            assert not (np.abs(train - body).max(axis=(1, 2)) == 0).any()
        for body in (c.source, c.identity, c.truth):
            assert not (np.abs(tests - body).max(axis=(1, 2)) == 0).any()


def test_ood_triplets_use_the_ood_identity_as_target(tiny_dataset):
    from nit_addon.lab.dataset import load_dataset

    sub = load_dataset(tiny_dataset.path / "dressed")
    cases = triplets(tiny_dataset, "dressed")
    assert len(cases) == len(sub.meta["identities"]) * 1 * len(tiny_dataset.meta["test_identities"])
    assert any(np.array_equal(cases[0].identity, sub.vertices[k]) for k in range(len(sub.vertices)))


def test_unknown_set_is_named(tiny_dataset):
    with pytest.raises(ValueError, match="unknown evaluation set 'motion'"):
        triplets(tiny_dataset, "motion")


def test_baselines_rank_as_expected(tiny_dataset, tmp_path):
    """The oracle (given the source's rest pose) beats the prior, which beats copying the source."""
    res = evaluate(triplets(tiny_dataset, "id-test"), baseline_methods())
    copy, oracle, prior = (
        res[k]["mean_mm"] for k in ("copy source", "oracle deformation transfer", "rotation prior")
    )
    assert oracle < prior < copy
    assert (
        res["rotation prior"]["per_vertex_mm"].shape[0] == res["rotation prior"]["triplets"] * 13718
    )
    cumulative_plot(res, tmp_path / "curve.png")
    assert (tmp_path / "curve.png").stat().st_size > 10_000
    assert "rotation prior" in markdown_table({"id-test": res})


def test_motion_evaluation_reports_error_and_jitter(tiny_dataset):
    from nit_addon.lab.evaluate import motion_evaluation

    res = motion_evaluation(tiny_dataset, model=None, max_cases=2)
    assert set(res) == {"prior"}
    assert 0 < res["prior"]["error_mm"] < 60 and res["prior"]["jitter_mm"] > 0


def test_motion_evaluation_runs_every_network_mode(tiny_dataset, tiny_model):
    """Every mode reaches transfer_sequence with options it takes (a renamed keyword once broke
    `nit evaluate --set motion` for every network mode while the prior-only test passed)."""
    from nit_addon.lab.evaluate import motion_evaluation

    res = motion_evaluation(tiny_dataset, model=tiny_model[0], max_cases=1, finetune_steps=2)
    assert set(res) == {"prior", "none", "identity", "frame", "refined"}
    assert all(np.isfinite(r["error_mm"]) and r["error_mm"] > 0 for r in res.values())


def test_the_self_set_asks_a_body_to_come_back_as_itself(tiny_dataset):
    from nit_addon.lab.evaluate import triplets

    cases = triplets(tiny_dataset, "self")
    assert cases and all(c.identity_key[0] == "self" for c in cases)
    for c in cases:
        assert np.array_equal(c.truth, c.source) and np.array_equal(c.identity, c.source_rest)


def test_the_table_holds_sets_that_ran_different_methods():
    """The posed-identity set has no oracle: beside a set that has one, its cell is a dash, and
    every method of either set has its row (``nit evaluate --set self --set posed-identity``
    crashed here)."""
    row = {"mean_mm": 1.0, "median_mm": 1.0, "pmd_e4": 1.0}
    table = markdown_table(
        {"self": {"copy source": row, "oracle deformation transfer": row}, "posed": {"NIT": row}}
    )
    lines = table.splitlines()
    assert len(lines) == 2 + 3
    assert lines[3] == "| oracle deformation transfer | 1.0 / 1.0 (1.0) | – |"
    assert lines[4] == "| NIT | – | 1.0 / 1.0 (1.0) |"


def test_the_dressed_source_set_swaps_the_dressed_sets_roles(tiny_dataset):
    """dressed-source: a clothed body posed is the pose source, a bare held-out identity the target;
    the same bodies as the dressed set's, roles swapped."""
    from nit_addon.lab.evaluate import triplets

    dressed, swapped = triplets(tiny_dataset, "dressed"), triplets(tiny_dataset, "dressed-source")
    assert swapped and len(swapped) == len(dressed)
    for s in swapped:
        (d,) = [
            d
            for d in dressed
            if np.array_equal(s.source, d.truth) and np.array_equal(s.truth, d.source)
        ]
        assert np.array_equal(s.source_rest, d.identity)
        assert np.array_equal(s.identity, d.source_rest)
        assert s.identity_key[0] == "main" and s.family == d.family
    keys = [s.identity_key for s in swapped]  # each target's cases together
    assert keys == sorted(keys, key=keys.index)
