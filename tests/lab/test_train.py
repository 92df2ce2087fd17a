import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from nit_addon.lab.train import NEUTRAL_SOURCE, TrainConfig, Triplets, train

pytestmark = pytest.mark.slow


def _cfg(ds, **kw):
    return TrainConfig(dataset=str(ds.path), batch_size=4, checkpoint_every=2, epochs=3, **kw)


def test_triplets_follow_section_3_4(tiny_dataset):
    ds = tiny_dataset
    trip = Triplets(ds, _cfg(ds))
    rows = trip.at_epoch(0)
    train_set = set(ds.split("train").tolist())
    # each mesh once a target
    assert len(rows) == len(train_set) and set(rows[:, 1].tolist()) == train_set
    for s, a, same, gt in rows:
        assert ds.identity[s] != ds.identity[a] and ds.identity[same] == ds.identity[a]
        if gt >= 0:  # labelled: the ground truth is the target's identity in the source's pose
            assert (
                ds.pose[gt] == ds.pose[s] and ds.identity[gt] == ds.identity[a] and gt in train_set
            )
    assert (rows[:, 3] >= 0).any() and (rows[:, 3] < 0).any()
    later = trip.at_epoch(5)
    changed = (later != rows).any(axis=1).mean()
    assert 0 < changed <= 0.1 + 1e-9  # a tenth re-sampled every 5 epochs
    assert np.array_equal(trip.at_epoch(4), rows) and np.array_equal(trip.at_epoch(5), later)


def test_no_labels_means_every_triplet_is_weak(tiny_dataset):
    rows = Triplets(tiny_dataset, _cfg(tiny_dataset, labelled_fraction=0.0)).at_epoch(0)
    assert (rows[:, 3] < 0).all()


def test_without_weak_triplets_every_target_is_labelled(tiny_dataset):
    ds = tiny_dataset
    rows = Triplets(ds, _cfg(ds, weak_triplets=False)).at_epoch(0)
    train_split = ds.split("train")
    assert (rows[:, 3] >= 0).all() and len(rows) == int((ds.pose[train_split] >= 0).sum())
    for s, a, _same, gt in rows:
        assert ds.pose[gt] == ds.pose[s] and ds.identity[gt] == ds.identity[a] != ds.identity[s]


def test_reverse_triplets_read_the_target_at_rest(tiny_dataset, tmp_path):
    """reverse_fraction: that share of the labelled targets gets the neutral body as its source
    and its own rest body as its truth; the other triplets are drawn as before, and none without
    it (older runs replay the same triplets); a run with them trains and resumes exactly."""
    ds = tiny_dataset
    plain = Triplets(ds, _cfg(ds, weak_triplets=False)).at_epoch(0)
    rows = Triplets(ds, _cfg(ds, weak_triplets=False, reverse_fraction=0.5)).at_epoch(0)
    assert np.array_equal(Triplets(ds, _cfg(ds, weak_triplets=False)).at_epoch(0), plain)
    reverse = rows[:, 0] == NEUTRAL_SOURCE
    assert 0.2 < reverse.mean() < 0.8 and (plain[:, 0] >= 0).all()
    rest = [p for p, m in enumerate(ds.meta["poses"]) if m["family"] == "rest"]
    for _s, a, same, gt in rows[reverse]:
        assert same == gt and ds.identity[gt] == ds.identity[a] and ds.pose[gt] == rest[0]
    for s, a, _same, gt in rows[~reverse]:
        assert ds.pose[gt] == ds.pose[s] and ds.identity[gt] == ds.identity[a] != ds.identity[s]
    cfg = _cfg(ds, weak_triplets=False, reverse_fraction=0.5, mirror=True)
    straight = train(
        TrainConfig(**{**cfg.__dict__, "max_steps": 4}), tmp_path / "a", progress=False
    )
    train(TrainConfig(**{**cfg.__dict__, "max_steps": 2}), tmp_path / "b", progress=False)
    resumed = train(TrainConfig(**{**cfg.__dict__, "max_steps": 4}), tmp_path / "b", progress=False)
    assert straight["checksums"] == resumed["checksums"]
    ordinary = train(
        TrainConfig(**{**cfg.__dict__, "max_steps": 4, "reverse_fraction": 0.0}),
        tmp_path / "c",
        progress=False,
    )
    assert ordinary["checksums"] != straight["checksums"]


@pytest.mark.parametrize("mirror", [False, True])
def test_interrupted_training_resumes_with_no_loss_of_progress(tiny_dataset, tmp_path, mirror):
    cfg = TrainConfig(**{**_cfg(tiny_dataset).__dict__, "mirror": mirror})
    straight = train(
        TrainConfig(**{**cfg.__dict__, "max_steps": 5}), tmp_path / "straight", progress=False
    )
    train(TrainConfig(**{**cfg.__dict__, "max_steps": 3}), tmp_path / "chunks", progress=False)
    resumed = train(
        TrainConfig(**{**cfg.__dict__, "max_steps": 5}), tmp_path / "chunks", progress=False
    )
    assert resumed["global_step"] == straight["global_step"] == 5
    assert resumed["checksums"] == straight["checksums"]
    log = (tmp_path / "chunks" / "log.csv").read_text().splitlines()
    # header + steps 1..5, none twice
    assert log[0].startswith("step,epoch,lr,total") and len(log) == 6
    ck = torch.load(tmp_path / "chunks" / "checkpoint.pt", weights_only=True)
    assert ck["global_step"] == 5


def test_a_run_folder_refuses_another_configuration(tiny_dataset, tmp_path):
    cfg = _cfg(tiny_dataset)
    train(TrainConfig(**{**cfg.__dict__, "max_steps": 1}), tmp_path / "run", progress=False)
    with pytest.raises(ValueError, match="another configuration"):
        train(
            TrainConfig(**{**cfg.__dict__, "max_steps": 2, "lr": 5e-4}),
            tmp_path / "run",
            progress=False,
        )


def test_unknown_config_keys_are_named():
    with pytest.raises(ValueError, match="unknown training option.*learning_rate"):
        TrainConfig.from_dict({"learning_rate": 1})


def test_two_process_ddp_keeps_replicas_identical(tiny_dataset, tmp_path):
    out = tmp_path / "ddp"
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node=2",
        "-m",
        "nit_addon.cli",
        "train",
        "--dataset",
        str(tiny_dataset.path),
        "--out",
        str(out),
        "--batch-size",
        "4",
        "--max-steps",
        "3",
        "--quiet",
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "replicas.json").read_text())
    assert rep["world_size"] == 2 and len(set(rep["checksums"])) == 1
    assert torch.load(out / "checkpoint.pt", weights_only=True)["global_step"] == 3


def test_init_weights_start_the_run(tiny_dataset, tmp_path):
    from nit_addon import new_model, save_model
    from nit_addon.lab.train import _checksum

    torch.manual_seed(7)
    start = new_model()
    torch.nn.init.normal_(start.out.linear.weight, std=1e-3)  # not what a fresh run would draw
    save_model(start, tmp_path / "start.safetensors")
    cfg = _cfg(tiny_dataset, init=str(tmp_path / "start.safetensors"), max_steps=0)
    assert train(cfg, tmp_path / "run", progress=False)["checksums"] == [_checksum(start)]
    with pytest.raises(ValueError, match="init weights"):
        bad = TrainConfig(**{**cfg.__dict__, "model": type(cfg.model)(channels=(8, 16, 32, 32))})
        train(bad, tmp_path / "other", progress=False)


def test_aligned_truth_removes_the_placement_from_l_rec(tiny_dataset, tmp_path):
    """A fresh network outputs its base exactly (zero-initialised last layer): on the first step
    l_rec is then the truth's distance to the base, which rigid alignment can only shrink."""
    rec = {}
    for align in (False, True):
        train(
            _cfg(tiny_dataset, align_truth=align, max_steps=1),
            tmp_path / str(align),
            progress=False,
        )
        row = (tmp_path / str(align) / "log.csv").read_text().splitlines()[1].split(",")
        rec[align] = float(row[5])
    assert rec[False] > 0 and rec[True] < 0.9 * rec[False]


def test_mirrored_triplets_change_the_training(tiny_dataset, tmp_path):
    cfg = _cfg(tiny_dataset)
    plain = train(
        TrainConfig(**{**cfg.__dict__, "max_steps": 2}), tmp_path / "plain", progress=False
    )
    mirrored_cfg = TrainConfig(**{**cfg.__dict__, "max_steps": 2, "mirror": True})
    mirrored = train(mirrored_cfg, tmp_path / "mirror", progress=False)
    assert plain["checksums"] != mirrored["checksums"]


def test_exported_weights_can_be_averaged_with_another_file(tiny_dataset, tmp_path):
    """export-weights --average-with: the run's weights and another file's mixed by the share
    given, recorded in the card; another network's file is refused."""
    from nit_addon import WEIGHTS_PATH, load_model, model_card, new_model, save_model
    from nit_addon.lab.commands import average_into
    from nit_addon.model import ModelConfig

    run = tmp_path / "run"
    train(
        TrainConfig(dataset=str(tiny_dataset.path), batch_size=4, max_steps=2), run, progress=False
    )
    model = new_model()
    model.load_state_dict(torch.load(run / "checkpoint.pt", weights_only=True)["model"])
    mine = {k: v.clone() for k, v in model.state_dict().items()}
    card = {}
    average_into(model, card, WEIGHTS_PATH, 0.7)
    theirs = load_model(WEIGHTS_PATH).state_dict()
    for k, v in model.state_dict().items():
        assert torch.allclose(v, 0.3 * mine[k] + 0.7 * theirs[k], atol=1e-7)
    assert card["averaged"]["their_share"] == 0.7
    assert card["averaged"]["their_training"] == model_card()["training"]
    # the shipped weights are an average themselves: the card keeps that too
    assert card["averaged"]["their_averaging"] == model_card()["averaged"]
    other = save_model(new_model(ModelConfig(latent=16)), tmp_path / "other.safetensors")
    with pytest.raises(ValueError, match="not the same network"):
        average_into(model, {}, other, 0.5)
    with pytest.raises(ValueError, match="share"):
        average_into(model, {}, WEIGHTS_PATH, 1.5)


def test_a_run_from_averaged_weights_says_so_in_its_card(tiny_dataset, tmp_path):
    """export-weights of a run that started from an average (as nit-v7 started from the shipped
    0.7 nit-v6 + 0.3 nit-v5): the card's history keeps the average, not just one of its runs."""
    from nit_addon import WEIGHTS_PATH, model_card
    from nit_addon.cli import main

    run = tmp_path / "run"
    train(_cfg(tiny_dataset, init=str(WEIGHTS_PATH), max_steps=1), run, progress=False)
    assert main(["export-weights", str(run), "-o", str(tmp_path / "w.safetensors")]) == 0
    started = model_card(tmp_path / "w.safetensors")["training"]["started_from"]
    shipped = model_card()
    assert started["weights"] == str(WEIGHTS_PATH) and started["training"] == shipped["training"]
    assert started["averaged"] == shipped["averaged"]


def test_weights_export_where_the_dataset_is_not(tiny_dataset, tmp_path, capsys):
    """A run trained on one machine exports on another that lacks its dataset: the run's
    data.json carries the card's account of the data. A run without it (from before data.json)
    and without its dataset gets an error that says why, and no weights file."""
    import shutil

    from nit_addon import model_card
    from nit_addon.cli import main
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.train import data_summary

    moved = tmp_path / "ds"
    shutil.copytree(tiny_dataset.path, moved)
    run = tmp_path / "run"
    train(_cfg(load_dataset(moved), max_steps=1), run, progress=False)
    expected = data_summary(tiny_dataset, Triplets(tiny_dataset, _cfg(tiny_dataset)))
    shutil.rmtree(moved)
    assert main(["export-weights", str(run), "-o", str(tmp_path / "w.safetensors")]) == 0
    assert model_card(tmp_path / "w.safetensors")["data"] == expected
    (run / "data.json").unlink()
    capsys.readouterr()
    assert main(["export-weights", str(run), "-o", str(tmp_path / "x.safetensors")]) == 2
    err = capsys.readouterr().err
    assert "not an ExtAnny dataset" in err and "has no data.json" in err
    assert not (tmp_path / "x.safetensors").exists()


def test_set_metrics_puts_new_figures_in_the_card_and_keeps_the_tensors(tmp_path):
    """nit set-metrics: the card's figures (and its clips', beside them) replaced, with the note
    of when they were measured; the rest of the card and every tensor as they were."""
    from nit_addon import WEIGHTS_PATH, load_model, model_card
    from nit_addon.cli import main
    from nit_addon.lab.train import _checksum

    (tmp_path / "eval.json").write_text(json.dumps({"pose-test": {"NIT refined": {"mean_mm": 1}}}))
    (tmp_path / "eval_motion.json").write_text(json.dumps({"refined": {"error_mm": 2}}))
    out = tmp_path / "w.safetensors"
    argv = ["set-metrics", str(WEIGHTS_PATH), "--metrics", str(tmp_path / "eval.json")]
    assert main([*argv, "--note", "today", "-o", str(out)]) == 0
    card, before = model_card(out), model_card()
    assert card["metrics"] == {
        "pose-test": {"NIT refined": {"mean_mm": 1}},
        "motion": {"refined": {"error_mm": 2}},
    }
    assert card["metrics_measured"] == "today"
    assert {k: v for k, v in card.items() if not k.startswith("metrics")} == {
        k: v for k, v in before.items() if not k.startswith("metrics")
    }
    assert _checksum(load_model(out)) == _checksum(load_model())


def test_a_run_cut_short_by_its_clock_fails_and_resumes(tiny_dataset, tmp_path, capsys):
    """`nit train --max-steps N` stopped by max_minutes before step N exits with an error that says
    so (a chain of runs, as `make train`, must not go on from it); the same command resumes it."""
    from nit_addon.cli import main

    run = tmp_path / "run"
    args = ["train", "--dataset", str(tiny_dataset.path), "--out", str(run), "--batch-size", "4"]
    args += ["--max-steps", "3", "--quiet"]
    assert main([*args, "--max-minutes", "1e-9"]) == 2  # one step, then out of time
    err = capsys.readouterr().err
    assert "stopped at its time limit (1e-09 minutes) at step 1 of 3" in err
    assert "run the same command again" in err
    assert main([*args, "--max-minutes", "1e-9"]) == 2
    assert "at step 2 of 3" in capsys.readouterr().err
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["global_step"] == 3
