"""`nit train`: weakly supervised training on ExtAnny (sections 3.2 and 3.4).

- Triplets per epoch: every training mesh is once the identity target; its pose source is a mesh of
  another identity (a labelled one, whose ground truth then exists, for a labelled target). A tenth
  of the triplets is re-sampled every 5 epochs. Labelled triplets use l_sup, the others l_weaksup.
- Resumable: a checkpoint (weights, optimiser, schedule, position in the epoch) is written every
  ``checkpoint_every`` steps and at the end; the same command resumes from it with no loss of
  progress. Triplets and batch orders are functions of (seed, epoch), so nothing else needs saving.
- Distributed: under ``torchrun --nproc_per_node=N`` each process takes its share of every batch and
  DistributedDataParallel averages the gradients (gloo on CPU, nccl on GPU).
"""

from __future__ import annotations

import csv
import gc
import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..files import atomic_path
from ..geometry import procrustes_align
from ..losses import Losses, LossWeights
from ..model import NIT, ModelConfig
from ..prior import RotationPrior
from ..refine import neutral_body
from ..template import load_template
from ..weights import load_model, new_model
from .dataset import Dataset, load_dataset


@dataclass
class TrainConfig:
    """Defaults are the paper's (section 3.4) unless a comment says otherwise."""

    dataset: str = "data/extanny"
    epochs: int = 500
    batch_size: int = 32  # global: split over the processes under torchrun
    lr: float = 1e-3
    lr_decay: float = 0.99  # per epoch
    resample_every: int = 5  # epochs
    resample_fraction: float = 0.1
    # share of the labelled part's meshes trained with l_sup (Table 1)
    labelled_fraction: float = 1.0
    seed: int = 0
    checkpoint_every: int = 50  # steps
    max_steps: int | None = None  # stop after this many steps in total (train in chunks)
    max_minutes: float | None = None  # or after this much wall time in this run
    # Not in the paper, off by default: move each ground truth rigidly (Procrustes) onto the base
    # (M_init, or the source) before l_rec. The data's global placement of the truth differs from
    # the prior's (pelvis on the source's pelvis) by 21 mm on average; the metric ignores it, and
    # without this the network spends its capacity on it (see the README).
    align_truth: bool = False
    # start from these weights (a NIT safetensors file) instead of random ones
    init: str | None = None
    # Not in the paper, on by default: also train on identity-only targets with l_weaksup. Off,
    # every triplet is labelled (l_sup): on ExtAnny the weak losses alone pull the network away from
    # the truth (the supervision ablation of the README), and two thirds of every batch were weak.
    weak_triplets: bool = True
    # Not in the paper, off by default: mirror each triplet left-right (all its meshes, and its
    # M_init) with probability one half. A mirrored body in a mirrored pose is as valid as the
    # original, so this doubles the poses and identities seen, at no cost in data synthesis.
    mirror: bool = False
    # Not in the paper, off by default: this share of the labelled triplets asks the reverse
    # question that the test-time refinement asks (``refine``): the template's neutral body as the
    # pose source, the target in any pose as the identity, and the target's own body at rest as the
    # truth. The rig route and the unposing of a posed identity read a body at rest this way, and
    # that reading's errors carry into the result's articulation and placement (the research log).
    reverse_fraction: float = 0.0
    weights: LossWeights = field(default_factory=LossWeights)
    model: ModelConfig = field(default_factory=ModelConfig)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown training option(s): {', '.join(sorted(unknown))}")
        d = dict(d)
        if isinstance(d.get("weights"), dict):
            d["weights"] = LossWeights(**d["weights"])
        if isinstance(d.get("model"), dict):
            m = dict(d["model"])
            if "channels" in m:
                m["channels"] = tuple(m["channels"])
            d["model"] = ModelConfig(**m)
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


# the source index of a reverse triplet (``TrainConfig.reverse_fraction``): the neutral body
NEUTRAL_SOURCE = -2


class Triplets:
    """(source, identity, same-identity mesh, ground truth or -1) index rows over a dataset's train
    split, deterministic in (seed, epoch). A source of NEUTRAL_SOURCE is the neutral body."""

    def __init__(self, ds: Dataset, cfg: TrainConfig):
        self.train = ds.split("train")
        ident, pose = ds.identity, ds.pose.copy()
        ids = np.unique(ident[self.train])
        posed = pose[self.train] >= 0  # the labelled part: identity and pose known
        n_use = int(round(cfg.labelled_fraction * int(posed.sum())))
        if cfg.labelled_fraction > 0:
            n_use = max(n_use, 1)
        rng = np.random.default_rng([cfg.seed, 7])
        use = set(rng.permutation(np.flatnonzero(posed))[:n_use].tolist())
        # targets trained with l_sup: a share of the labelled part (all of it by default); their
        # sources and ground truths come from the whole labelled part
        self.labelled = np.array([k in use for k in range(len(self.train))])
        self.by_identity = {int(i): self.train[ident[self.train] == i] for i in ids}
        self.lab_by_key = {(int(ident[i]), int(pose[i])): int(i) for i in self.train[posed]}
        self.labelled_meshes = self.train[posed]
        rest_poses = [p for p, m in enumerate(ds.meta["poses"]) if m["family"] == "rest"]
        # each identity's rest body in the train split, the truth of its reverse triplets
        self.rest_of = {
            int(i): self.lab_by_key[(int(i), rest_poses[0])]
            for i in ids
            if rest_poses and (int(i), rest_poses[0]) in self.lab_by_key
        }
        if cfg.reverse_fraction > 0 and not self.rest_of:
            raise ValueError("reverse triplets need the identities' rest bodies in the train split")
        if not cfg.weak_triplets:  # targets from the labelled share only
            self.train, self.labelled = self.train[self.labelled], self.labelled[self.labelled]
        self.identity = ident
        self.pose = pose
        self.cfg = cfg

    def _one(self, k: int, rng: np.random.Generator) -> tuple[int, int, int, int]:
        a = int(self.train[k])
        ia = int(self.identity[a])
        if self.labelled[k]:
            # no draw without reverse triplets, so that older runs replay the same triplets
            if self.cfg.reverse_fraction > 0 and ia in self.rest_of:
                if rng.random() < self.cfg.reverse_fraction:
                    rest = self.rest_of[ia]
                    return NEUTRAL_SOURCE, a, rest, rest
            while True:
                s = int(self.labelled_meshes[rng.integers(len(self.labelled_meshes))])
                gt = self.lab_by_key.get((ia, int(self.pose[s])))
                if self.identity[s] != ia and gt is not None:
                    return s, a, gt, gt
        while True:
            s = int(self.train[rng.integers(len(self.train))])
            if self.identity[s] != ia:
                break
        same = self.by_identity[ia]
        others = same[same != a]
        m = int(others[rng.integers(len(others))]) if len(others) else a
        return s, a, m, -1

    def at_epoch(self, epoch: int) -> np.ndarray:
        """(N, 4) int64 triplets in use during an epoch, replaying the re-samplings before it."""
        rng = np.random.default_rng([self.cfg.seed, 0])
        rows = np.array([self._one(k, rng) for k in range(len(self.train))], dtype=np.int64)
        for e in range(self.cfg.resample_every, epoch + 1, self.cfg.resample_every):
            rng = np.random.default_rng([self.cfg.seed, 1, e])
            pick = rng.choice(
                len(rows), max(1, int(round(self.cfg.resample_fraction * len(rows)))), replace=False
            )
            for k in pick:
                rows[k] = self._one(int(k), rng)
        return rows


class _TrainStep(nn.Module):
    """The forward of one training batch, as one module so that DDP sees every parameter use."""

    def __init__(self, model: NIT):
        super().__init__()
        self.model = model

    def forward(self, source, identity, same, base):
        pred, z = self.model.forward_level1(source, identity, base)
        return pred, z, self.model.encode(same)


class Bodies:
    """A dataset's bodies by index, NEUTRAL_SOURCE the template's neutral body (float32)."""

    def __init__(self, ds: Dataset):
        self.vertices = ds.vertices
        self.neutral = neutral_body().astype(np.float32)

    def __getitem__(self, i: int) -> np.ndarray:
        return self.neutral if i == NEUTRAL_SOURCE else np.asarray(self.vertices[i])


class PriorCache:
    """Rotation-prior bases M_init (13718, 3) float32 for (source, identity) pairs, computed on
    first use (about 0.1 s each) and kept (165 kB each: 250 MB for a 1,536-mesh train split)."""

    def __init__(self, bodies: Bodies):
        self.bodies = bodies
        self.cache: dict[tuple[int, int], np.ndarray] = {}

    def get(self, source: int, identity: int) -> np.ndarray:
        key = (source, identity)
        if key not in self.cache:
            prior = RotationPrior(self.bodies[identity])
            self.cache[key] = prior.pose_like(self.bodies[source]).astype(np.float32)
        return self.cache[key]


def _level1_indices() -> np.ndarray:
    return load_template().levels[1].down.indices.astype(np.int64)


def _checksum(model: nn.Module) -> str:
    h = hashlib.sha256()
    for k, v in sorted(model.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _dist_info() -> tuple[int, int]:
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def _truncate_log(path: Path, last_step: int) -> None:
    """Keep log.csv's rows up to ``last_step`` (the checkpoint's), whole or not at all."""
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    kept = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= last_step]
    if len(kept) == len(rows):
        return
    with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
        csv.writer(f).writerows(kept)


def data_summary(ds, triplets: Triplets) -> dict:
    """The model card's account of a run's data: the generator and its arguments, and how many
    meshes and targets the train split holds."""
    return {
        "generator": ds.meta["generator"],
        "seed": ds.meta["seed"],
        "arguments": ds.meta["arguments"],
        "train_meshes": len(ds.split("train")),
        "train_targets": len(triplets.train),
    }


def train(cfg: TrainConfig, out: str | Path, progress: bool = True) -> dict:
    """Train (or resume) into the folder ``out``: config.json, data.json (the card's account of the
    data), checkpoint.pt, log.csv, and at the end replicas.json (per-process weight checksums
    under DDP). Returns a summary dict."""
    out = Path(out)
    rank, world = _dist_info()
    own_group = world > 1 and not torch.distributed.is_initialized()
    if own_group:
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    device = torch.device(
        f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available() else "cpu"
    )
    if cfg.batch_size % world:
        raise ValueError(f"batch size {cfg.batch_size} does not split over {world} processes")
    cfg_path = out / "config.json"
    if cfg_path.exists():
        saved = TrainConfig.from_dict(json.loads(cfg_path.read_text()))
        same_run = {
            k: v
            for k, v in saved.to_dict().items()
            if k not in ("max_steps", "max_minutes", "epochs")
        }
        if same_run != {
            k: v
            for k, v in cfg.to_dict().items()
            if k not in ("max_steps", "max_minutes", "epochs")
        }:
            raise ValueError(f"{out} holds a run with another configuration; use a new folder")
    ds = load_dataset(cfg.dataset)  # before anything is written: a wrong dataset leaves nothing
    # a resumed run must retrace the same steps
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.manual_seed(cfg.seed)
    model = new_model(cfg.model).to(device)
    # a resumed run has its own weights
    if cfg.init is not None and not (out / "checkpoint.pt").exists():
        start = load_model(cfg.init)
        if start.config != cfg.model:
            raise ValueError(
                f"init weights {cfg.init} are for {start.config}, this run trains {cfg.model}"
            )
        model.load_state_dict(start.state_dict())  # copies into the model's tensors, on its device
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.lr_decay)
    start_epoch, start_step, global_step = 0, 0, 0
    ckpt_path = out / "checkpoint.pt"
    if ckpt_path.exists():
        ck = torch.load(ckpt_path, map_location=device, weights_only=True)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        start_epoch, start_step, global_step = (
            int(ck["epoch"]),
            int(ck["step_in_epoch"]),
            int(ck["global_step"]),
        )
    step_fn = _TrainStep(model)
    if world > 1:
        # the buffers are the template's sparse sampling matrices: constants that need no broadcast
        step_fn = nn.parallel.DistributedDataParallel(step_fn, broadcast_buffers=False)
    losses = Losses().to(device)
    triplets = Triplets(ds, cfg)
    v = Bodies(ds)
    priors = PriorCache(v) if cfg.model.base == "prior" else None
    kept = _level1_indices()
    tmpl = load_template()
    per_rank = cfg.batch_size // world
    # whole batches only, so every process gets its share
    n_batches = len(triplets.train) // cfg.batch_size
    if n_batches == 0:
        raise ValueError(
            f"the train split has {len(triplets.train)} meshes, fewer than one batch of "
            f"{cfg.batch_size}"
        )
    log_path = out / "log.csv"
    log_fields = ["step", "epoch", "lr", "total", "lat", "rec", "lap", "rig", "seconds"]
    if rank == 0:  # every check has passed: the run's folder is written from here on
        out.mkdir(parents=True, exist_ok=True)
        if not cfg_path.exists():
            cfg_path.write_text(json.dumps(cfg.to_dict(), indent=1))
        # what the model card says of the data, so that weights export where the dataset is not
        (out / "data.json").write_text(json.dumps(data_summary(ds, triplets), indent=1))
        if not log_path.exists():
            with log_path.open("w", newline="") as f:
                csv.writer(f).writerow(log_fields)
        else:  # resumed: the steps logged after the checkpoint are done again, so drop them
            _truncate_log(log_path, global_step)
    t_start = time.time()
    bar = None
    if progress and rank == 0:
        from tqdm import tqdm

        bar = tqdm(
            total=cfg.epochs * n_batches, initial=global_step, desc="train", dynamic_ncols=True
        )

    def save(epoch: int, step_in_epoch: int) -> None:
        if rank != 0:
            return
        state = {
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "epoch": epoch,
            "step_in_epoch": step_in_epoch,
            "global_step": global_step,
        }
        with atomic_path(ckpt_path) as tmp:
            torch.save(state, tmp)

    # already there: nothing to do
    stopped = cfg.max_steps is not None and global_step >= cfg.max_steps
    timed_out = False
    epoch = start_epoch
    while epoch < cfg.epochs and not stopped:
        rows = triplets.at_epoch(epoch)
        order = np.random.default_rng([cfg.seed, 2, epoch]).permutation(len(rows))
        for b in range(start_step if epoch == start_epoch else 0, n_batches):
            batch = rows[order[b * cfg.batch_size : (b + 1) * cfg.batch_size]][
                rank * per_rank : (rank + 1) * per_rank
            ]
            flip = np.zeros(len(batch), dtype=bool)
            if cfg.mirror:
                flip = np.random.default_rng([cfg.seed, 3, epoch, b, rank]).random(len(batch)) < 0.5

            def batch_of(bodies: list[np.ndarray], flip=flip) -> torch.Tensor:
                """The stacked bodies (a copy) with the flipped triplets' mirrored, on the
                device."""
                out_ = np.stack(bodies)
                out_[flip] = tmpl.reflect(out_[flip])
                return torch.from_numpy(out_).to(device)

            src, ident, same = (batch_of([v[i] for i in batch[:, c]]) for c in range(3))
            labelled = torch.from_numpy(batch[:, 3] >= 0).to(device)
            truth = batch_of([v[i] for i in np.where(batch[:, 3] >= 0, batch[:, 3], batch[:, 0])])[
                :, kept
            ]
            base = None
            if priors is not None:
                # the prior commutes with the mirror (the neutral body is symmetric to 0.4 mm):
                # reflect M_init
                base = batch_of([priors.get(int(s), int(i)) for s, i in batch[:, :2]])
            if cfg.align_truth:
                onto = (src if base is None else base)[:, kept].cpu().numpy()
                truth = torch.from_numpy(
                    procrustes_align(truth.cpu().numpy(), onto).astype(np.float32)
                ).to(device)
            pred, z, z_same = step_fn(src, ident, same, base)
            terms = losses.training(
                cfg.weights, pred, ident[:, kept], z, z_same, truth=truth, labelled=labelled
            )
            opt.zero_grad(set_to_none=True)
            terms["total"].backward()
            opt.step()
            global_step += 1
            if rank == 0:
                with log_path.open("a", newline="") as f:
                    csv.writer(f).writerow(
                        [
                            global_step,
                            epoch,
                            opt.param_groups[0]["lr"],
                            *(f"{terms[k].item():.6g}" for k in log_fields[3:8]),
                            f"{time.time() - t_start:.1f}",
                        ]
                    )
            if bar is not None:
                bar.update(1)
                bar.set_postfix(
                    {k: f"{terms[k].item():.3g}" for k in ("total", "rec", "lap", "rig")}
                )
            done_epoch = b + 1 == n_batches
            out_of_time = (
                cfg.max_minutes is not None and time.time() - t_start > 60 * cfg.max_minutes
            )
            # every process must stop at the same step
            if cfg.max_minutes is not None and world > 1:
                flag = torch.tensor([float(out_of_time)], device=device)
                torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
                out_of_time = bool(flag.item())
            out_of_steps = cfg.max_steps is not None and global_step >= cfg.max_steps
            if done_epoch:
                sched.step()
            if out_of_time or out_of_steps or global_step % cfg.checkpoint_every == 0 or done_epoch:
                save(epoch + 1 if done_epoch else epoch, 0 if done_epoch else b + 1)
            if out_of_time or out_of_steps:
                last = done_epoch and epoch + 1 >= cfg.epochs  # the run is over anyway
                stopped, timed_out = True, out_of_time and not out_of_steps and not last
                break
        epoch += 1
    if bar is not None:
        bar.close()
    sums = [_checksum(model)]
    if world > 1:
        gathered = [None] * world
        torch.distributed.all_gather_object(gathered, sums[0])
        sums = gathered
    if rank == 0:
        (out / "replicas.json").write_text(json.dumps({"world_size": world, "checksums": sums}))
    if own_group:
        # the DDP wrapper holds the process group: release it and let every process arrive before
        # the group goes, or gloo's worker threads can outlive it and abort the interpreter at exit
        del step_fn
        gc.collect()
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return {
        "global_step": global_step,
        "epoch": epoch,
        "checksums": sums,
        "stopped_early": stopped,
        "out_of_time": timed_out,  # stopped by max_minutes before max_steps and the last epoch
    }
