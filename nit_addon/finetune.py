"""Test-time fine-tuning (section 3.3): a few Adam steps on a private copy of the network, with the
self-supervised loss of eq. 8 (Laplacian and rigidity to the identity target, L2 to the initial
result). The loaded model is never changed.

Two deviations from the paper. It feeds the initial result M̃ back as the pose input; we keep the
original pose source (and base) as inputs. And by default the losses compare with the refined
result of ``refine.consensus`` (l_lap and l_rig) and stay near it (l_reg), where the paper compares
with the identity target and stays near M̃: a fine-tune then teaches the network its own consensus,
which for a clip (one fine-tune on its keyframes) carries the consensus to every frame at the
feed-forward cost. ``FinetuneConfig.reference`` selects the paper's form. Animations add a mode the
paper lacks: one fine-tune per identity on a few frames of the clip, then every frame feed-forward
with those weights.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, field

import torch

from .defaults import DEFAULT_FINETUNE_STEPS
from .losses import FinetuneWeights, Losses
from .model import NIT
from .tensors import freeze


@dataclass(frozen=True)
class FinetuneConfig:
    steps: int = DEFAULT_FINETUNE_STEPS  # section 3.4
    lr: float = 1e-4  # section 3.4
    # α_lap 10, α_rig 1, α_reg 0.1
    weights: FinetuneWeights = field(default_factory=FinetuneWeights)
    seed: int = 0
    # what l_lap and l_rig compare with: "consensus" (the refined result of ``refine.consensus``,
    # which then also stands for the initial result of l_reg; the caller computes it), "prior" (the
    # identity already in the source's pose, M_init, where the network rides on the prior) or
    # "identity" (eq. 8 as written: the identity target as given, usually its rest pose). See the
    # README for all three.
    reference: str = "consensus"


@functools.lru_cache(maxsize=2)
def _losses(device: str = "cpu") -> Losses:
    return Losses().to(device)


def finetune(
    model: NIT,
    sources: torch.Tensor,
    identity: torch.Tensor,
    bases: torch.Tensor | None,
    cfg: FinetuneConfig = FinetuneConfig(),
    consensus: torch.Tensor | None = None,
) -> NIT:
    """A fine-tuned copy of ``model`` for one identity. sources (K, 13718, 3) pose sources (one
    frame, or a few frames of a clip), identity (13718, 3), bases (K, 13718, 3) their M_init (None
    for a source-based model), consensus (K, 13718, 3) their refined results (needed for the
    "consensus" reference only). Deterministic for a fixed seed."""
    steps = iter_finetune(model, sources, identity, bases, cfg, consensus)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def iter_finetune(
    model: NIT,
    sources: torch.Tensor,
    identity: torch.Tensor,
    bases: torch.Tensor | None,
    cfg: FinetuneConfig = FinetuneConfig(),
    consensus: torch.Tensor | None = None,
):
    """``finetune`` as a generator: yields the number of steps done after each step, and returns the
    fine-tuned copy (as StopIteration's value), so that a UI can show progress and stop in
    between."""
    was_deterministic = torch.are_deterministic_algorithms_enabled()
    # scatter-adds in backward must not race
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        return (yield from _finetune(model, sources, identity, bases, cfg, consensus))
    finally:
        torch.use_deterministic_algorithms(was_deterministic)


REFERENCES = ("consensus", "prior", "identity")


def _finetune(model: NIT, sources, identity, bases, cfg: FinetuneConfig, consensus=None):
    if cfg.reference not in REFERENCES:
        raise ValueError(f"reference must be one of {', '.join(REFERENCES)}, got {cfg.reference!r}")
    if cfg.reference == "consensus" and (consensus is None or consensus.shape != sources.shape):
        raise ValueError(
            "the 'consensus' reference needs the refined results of the sources, one per source"
        )
    torch.manual_seed(cfg.seed)
    tuned = copy.deepcopy(model)
    tuned.train()
    for p in tuned.parameters():
        p.requires_grad_(True)
    losses = _losses(str(sources.device))
    kept = tuned.down(1).coalesce().indices()[1]
    k = len(sources)
    ident = identity[None].expand(k, -1, -1)
    base_l1 = (sources if bases is None else bases)[:, kept]
    if cfg.reference == "consensus":  # the refined result is both what to keep and where to stay
        ident_l1 = initial = consensus[:, kept]
    else:
        with torch.no_grad():
            initial, _ = tuned.forward_level1(sources, ident, bases)
        ident_l1 = ident[:, kept]
        if cfg.reference == "prior" and bases is not None:
            ident_l1 = bases[:, kept]  # the pose's own creases are not pulled back to the rest pose
    opt = torch.optim.Adam(tuned.parameters(), lr=cfg.lr)
    conditioning = tuned.condition(sources, bases)
    for step in range(cfg.steps):
        z = tuned.encode(ident[:1]).expand(k, -1)
        pred = base_l1 + tuned.decode_offsets(z, conditioning)
        loss = losses.finetune(cfg.weights, pred, ident_l1, initial)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        yield step + 1
    return freeze(tuned)
