"""The network's side of a transfer, in the canonical frame (``placement``): batches of frames,
test-time fine-tuning per identity or per frame, and the consensus of ``refine``. The front door
(``api``) checks the inputs, places the bodies and calls this; it needs torch."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import NamedTuple

import numpy as np
import torch

from .defaults import KEYFRAMES_FOR_IDENTITY_FINETUNE
from .events import Progress
from .finetune import FinetuneConfig, iter_finetune
from .model import NIT
from .prior import RotationPrior
from .refine import anchored, combine, consensus, consensus_parts
from .tensors import device_of, to_numpy, to_tensor
from .validate import checked_result


class Results(NamedTuple):
    """Canonical results (n, V, 3) float32 of frames ``start`` to start + n - 1; ``anchored``
    (n,) bool: those that the refinement stood where their source's pose puts them
    (``refine.anchored``), which the front door places halfway between there and where
    ``placement.Stance`` places them (``api._Placing``); all False without ``refine``."""

    start: int
    vertices: np.ndarray
    anchored: np.ndarray
    # (n, V, 3) canonical: each source's build at rest (``refine.Parts.builds``), which
    # ``placement.Stance`` turns the result from; None where the refinement did not read it
    builds: np.ndarray | None = None


def run_chunks(
    model: NIT,
    n_frames: int,
    frames_at: Callable[[Sequence[int]], np.ndarray],
    identity: np.ndarray,
    prior: Callable[[], RotationPrior],
    mode: str,
    cfg: FinetuneConfig,
    chunk: int = 16,
    refine: bool = False,
    correct_turns: bool = True,
) -> Iterator[Progress | Results]:
    """Batch transfer of ``n_frames`` canonical sources onto one canonical identity (V, 3), as
    events: ``Progress`` after every fine-tune step, ``Results`` of (n, V, 3) float32 canonical
    results. ``frames_at(indices)`` gives those frames' canonical sources (n, V, 3) float64, asked
    for a chunk at a time (and for the fine-tune's keyframes), so that no more than a chunk is in
    memory. ``prior()`` gives the identity's factorised RotationPrior (asked for only when needed).
    The fine-tune for mode "identity" runs before the first chunk; mode "frame" yields frame by
    frame. ``refine`` replaces each network answer by the consensus of ``refine.consensus``;
    ``correct_turns``: its rig route corrects the source's turns (False for sources read through a
    registration: ``refine.consensus_parts``)."""
    steps = cfg.steps
    to_consensus = steps > 0 and mode != "none" and cfg.reference == "consensus"
    uses_prior = model.config.base == "prior"
    rp = prior() if uses_prior or refine or to_consensus else None
    dev = device_of(model)  # the network's device; the prior runs on the CPU
    ident_t = to_tensor(identity, dev)

    def bases(sources: np.ndarray) -> np.ndarray | None:
        return np.stack([rp.pose_like(x) for x in sources]) if uses_prior else None

    def direct(net: NIT, sources: np.ndarray, b: np.ndarray | None, z=None) -> np.ndarray:
        n = len(sources)
        with torch.no_grad():
            zz = None if z is None else z.expand(n, -1)
            idents = ident_t[None].expand(n, -1, -1)
            out = to_numpy(net(to_tensor(sources, dev), idents, base=to_tensor(b, dev), z=zz))
            return checked_result(out, "the network's answer")

    def tune(sources: np.ndarray, b: np.ndarray | None, parts=None):
        """Fine-tune on ``sources``; returns the tuned copy (through ``yield from``)."""
        target = None
        if to_consensus:
            # the consensus where the network places its answers, not stood on its anchor
            if parts is not None:
                refined = combine(parts, stand=False)
            else:
                refined = consensus(
                    model, sources, identity, rp, b, stand=False, correct=correct_turns
                )
            target = to_tensor(refined, dev)
        src_t = to_tensor(sources, dev)
        tuning = iter_finetune(model, src_t, ident_t, to_tensor(b, dev), cfg, target)
        while True:
            try:
                done = next(tuning)
            except StopIteration as finished:
                return finished.value
            yield Progress("fine-tune", done, steps)

    if mode == "frame" and steps > 0:
        for k in range(n_frames):
            sources = frames_at([k])
            b = bases(sources)
            parts = None
            if refine or to_consensus:
                parts = consensus_parts(model, sources, identity, rp, b, correct_turns)
            tuned = yield from tune(sources, b, parts)
            out = direct(tuned, sources, b)
            placed, builds = np.zeros(1, dtype=bool), None
            # the tuned copy answers the direct question; the other three stay as they were
            if refine:
                out, placed, builds = combine(parts, out), anchored(parts), parts.builds
            yield Results(k, out.astype(np.float32), placed, builds)
        return
    net = model
    if mode == "identity" and steps > 0:
        n_keys = min(KEYFRAMES_FOR_IDENTITY_FINETUNE, n_frames)
        keys = np.unique(np.linspace(0, n_frames - 1, n_keys).round()).astype(np.int64)
        key_sources = frames_at(keys)
        net = yield from tune(key_sources, bases(key_sources))
    with torch.no_grad():
        z = net.encode(ident_t[None])
    for s in range(0, n_frames, chunk):
        sources = frames_at(range(s, min(s + chunk, n_frames)))
        b = bases(sources)
        placed, builds = np.zeros(len(sources), dtype=bool), None
        if refine:
            parts = consensus_parts(model, sources, identity, rp, b, correct_turns)
            out = combine(parts, None if net is model else direct(net, sources, b, z))
            placed, builds = anchored(parts), parts.builds
        else:
            out = direct(net, sources, b, z)
        yield Results(s, out.astype(np.float32), placed, builds)


def morph_codes(
    model: NIT,
    source: np.ndarray,
    identities: tuple[np.ndarray, np.ndarray],
    priors: tuple[Callable[[], RotationPrior], Callable[[], RotationPrior]],
    weights: np.ndarray,
) -> np.ndarray:
    """Decode a canonical source (V, 3) with identity codes interpolated between two canonical
    identities, z = (1 - w) z_A + w z_B; for a network on the prior the base is blended the same
    way. Returns (len(weights), V, 3) float32, canonical."""
    dev = device_of(model)

    def tensor(x: np.ndarray) -> torch.Tensor:
        return to_tensor(x, dev)[None]

    src_t = tensor(source)
    with torch.no_grad():
        za, zb = (model.encode(tensor(x)) for x in identities)
        bases = [None, None]
        if model.config.base == "prior":
            bases = [tensor(p().pose_like(source)) for p in priors]
        out = np.empty((len(weights), *source.shape), dtype=np.float32)
        for k, wk in enumerate(weights):
            z = (1.0 - wk) * za + wk * zb
            base = None if bases[0] is None else (1.0 - wk) * bases[0] + wk * bases[1]
            out[k] = to_numpy(model(src_t, src_t, base=base, z=z)[0])
    return out
