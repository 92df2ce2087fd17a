"""What a killed or mistaken offline run leaves behind (issue 16's case 14)."""

import csv
import shutil

import pytest

from nit_addon.lab.dataset import make_dataset
from nit_addon.lab.train import TrainConfig, train

pytestmark = pytest.mark.slow


def _cfg(ds, **kw):
    return TrainConfig(dataset=str(ds.path), batch_size=4, checkpoint_every=4, epochs=3, **kw)


def test_a_killed_runs_hidden_folder_is_removed_by_the_next(tmp_path):
    out = tmp_path / "set"
    dead = 2**22 + 12345  # above the kernel's pid limit: no process has it
    for kind in ("tmp", "old"):
        stale = tmp_path / f".set.{kind}-{dead}"
        stale.mkdir()
        (stale / "vertices.npy").write_bytes(b"\0" * 1000)
    make_dataset(
        out,
        identities=2,
        poses=3,
        weak_identities=0,
        test_identities=1,
        test_poses=1,
        extreme_identities=0,
        dressed_identities=0,
        motion_frames=0,
        progress=False,
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]


def test_a_resumed_runs_log_holds_every_step_once(tiny_dataset, tmp_path):
    """A kill between a checkpoint and the next: the steps after the checkpoint run again, and
    the log keeps them once."""
    run = tmp_path / "run"
    train(_cfg(tiny_dataset, max_steps=4), run, progress=False)
    shutil.copy(run / "checkpoint.pt", tmp_path / "at4.pt")
    train(_cfg(tiny_dataset, max_steps=6), run, progress=False)
    shutil.copy(tmp_path / "at4.pt", run / "checkpoint.pt")  # killed at 6 before checkpointing
    train(_cfg(tiny_dataset, max_steps=6), run, progress=False)
    steps = [int(r["step"]) for r in csv.DictReader((run / "log.csv").open())]
    assert steps == sorted(set(steps)) and steps[-1] == 6


def test_a_wrong_dataset_writes_nothing_that_blocks_the_right_one(tiny_dataset, tmp_path):
    run = tmp_path / "run"
    with pytest.raises((FileNotFoundError, ValueError)):
        train(TrainConfig(dataset=str(tmp_path / "no-such-set"), batch_size=4), run, progress=False)
    assert not run.exists() or not list(run.iterdir())
    summary = train(_cfg(tiny_dataset, max_steps=1), run, progress=False)
    assert summary["checksums"]
