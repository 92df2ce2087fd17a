"""The network's side of a transfer, in the canonical frame (``placement``): batches of frames,
test-time fine-tuning per identity or per frame, and the consensus of ``refine``. The front door
(``api``) checks the inputs, places the bodies and calls this; it needs torch."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import torch

from .defaults import KEYFRAMES_FOR_IDENTITY_FINETUNE
from .events import Frames, Progress
from .finetune import FinetuneConfig, iter_finetune
from .model import NIT
from .prior import RotationPrior
from .refine import combine, consensus, consensus_parts
from .tensors import device_of, to_numpy, to_tensor
from .validate import checked_result


def run_chunks(
    model: NIT,
    sources: np.ndarray,
    identity: np.ndarray,
    prior: Callable[[], RotationPrior],
    mode: str,
    cfg: FinetuneConfig,
    chunk: int = 16,
    refine: bool = False,
) -> Iterator[Progress | Frames]:
    """Batch transfer of canonical sources (T, V, 3) onto one canonical identity (V, 3), as events:
    ``Progress`` after every fine-tune step, ``Frames`` of (n, V, 3) float32 canonical results.
    ``prior()`` gives the identity's factorised RotationPrior (asked for only when needed). The
    fine-tune for mode "identity" runs before the first chunk; mode "frame" yields frame by frame.
    ``refine`` replaces each network answer by the consensus of ``refine.consensus``."""
    steps = cfg.steps
    to_consensus = steps > 0 and mode != "none" and cfg.reference == "consensus"
    uses_prior = model.config.base == "prior"
    rp = prior() if uses_prior or refine or to_consensus else None
    dev = device_of(model)  # the network's device; the prior runs on the CPU
    ident_t = to_tensor(identity, dev)
    src_t = to_tensor(sources, dev)

    def bases(idx) -> np.ndarray | None:
        return np.stack([rp.pose_like(sources[k]) for k in idx]) if uses_prior else None

    def direct(net: NIT, s: int, e: int, b: np.ndarray | None, z=None) -> np.ndarray:
        with torch.no_grad():
            zz = None if z is None else z.expand(e - s, -1)
            idents = ident_t[None].expand(e - s, -1, -1)
            out = to_numpy(net(src_t[s:e], idents, base=to_tensor(b, dev), z=zz))
            return checked_result(out, "the network's answer")

    def tune(idx: np.ndarray, b: np.ndarray | None, parts=None):
        """Fine-tune on the frames idx; returns the tuned copy (through ``yield from``)."""
        target = None
        if to_consensus:
            if parts is not None:
                refined = combine(parts)
            else:
                refined = consensus(model, sources[idx], identity, rp, b)
            target = to_tensor(refined, dev)
        tuning = iter_finetune(model, src_t[idx], ident_t, to_tensor(b, dev), cfg, target)
        while True:
            try:
                done = next(tuning)
            except StopIteration as finished:
                return finished.value
            yield Progress("fine-tune", done, steps)

    if mode == "frame" and steps > 0:
        for k in range(len(sources)):
            b = bases([k])
            parts = None
            if refine or to_consensus:
                parts = consensus_parts(model, sources[k : k + 1], identity, rp, b)
            tuned = yield from tune(np.array([k]), b, parts)
            out = direct(tuned, k, k + 1, b)
            # the tuned copy answers the direct question; the other three stay as they were
            if refine:
                out = combine(parts, out)
            yield Frames(k, out.astype(np.float32))
        return
    net = model
    if mode == "identity" and steps > 0:
        n_keys = min(KEYFRAMES_FOR_IDENTITY_FINETUNE, len(sources))
        keys = np.unique(np.linspace(0, len(sources) - 1, n_keys).round()).astype(np.int64)
        net = yield from tune(keys, bases(keys))
    with torch.no_grad():
        z = net.encode(ident_t[None])
    for s in range(0, len(sources), chunk):
        e = min(s + chunk, len(sources))
        b = bases(range(s, e))
        if refine:
            parts = consensus_parts(model, sources[s:e], identity, rp, b)
            out = combine(parts, None if net is model else direct(net, s, e, b, z))
        else:
            out = direct(net, s, e, b, z)
        yield Frames(s, out.astype(np.float32))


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
