"""Test-time refinement by consensus (not in the paper): four estimates of the same result, averaged.

The network's errors are not the same when it is asked the same question in another way, so their
mean is closer to the truth than any one of them (measured in the README). For a pose source S and
an identity I, both in the canonical frame (facing -Y, pelvis at the origin):

1. **Direct**: N(S, I), the network's answer.
2. **Mirrored**: mirror both bodies left-right, ask the network, mirror the answer back. A
   mirrored body in a mirrored pose is as valid a question as the original.
3. **Cycle**: ask the network the reverse question, the source's body in the identity's pose,
   S_I = N(I, S) (also asked mirrored, and the two averaged). The deformation from S_I to S is
   then the source's own pose change, measured on its own body: classical deformation transfer
   (Sumner-Popovic) applies it to I. This is the oracle baseline of the evaluation, with the
   oracle's rest pose replaced by the network's estimate S_I.

The result is ``(direct + mirrored) / 4 + cycle / 2``: equal weight to the network's two direct
answers and to the geometric route, chosen a priori and not fitted on a test set. Cost: four
network passes, one factorisation of the source's mesh (for the reverse question's prior) and one
Poisson solve on the identity's, already factorised.
"""

from __future__ import annotations

import numpy as np
import torch

from .model import NIT
from .prior import RotationPrior
from .template import load_template

DIRECT_WEIGHT = 0.25  # the direct answer's share; the mirrored one has as much, the cycle the rest


def consensus(net: NIT, sources: np.ndarray, identity: np.ndarray, prior: RotationPrior | None,
              bases: np.ndarray | None) -> np.ndarray:  # fmt: skip
    """Refined results (n, V, 3) float64 for canonical sources (n, V, 3) and one canonical identity
    (V, 3). ``prior`` is the identity's factorised RotationPrior (its solver does the deformation
    transfer), ``bases`` the sources' M_init from it (None for a network that rides on the source)."""
    return combine(*consensus_parts(net, sources, identity, prior, bases))


def combine(direct: np.ndarray, others: np.ndarray) -> np.ndarray:
    """The consensus from its parts (``consensus_parts``), the direct answers possibly replaced."""
    return DIRECT_WEIGHT * direct + others


def consensus_parts(net: NIT, sources: np.ndarray, identity: np.ndarray, prior: RotationPrior | None,
                    bases: np.ndarray | None, need_direct: bool = True):  # fmt: skip
    """(direct answers, the weighted sum of the other three) of ``consensus``: the consensus is
    ``combine(direct, others)``. A network fine-tuned for this identity may then replace the
    direct answers; the other three questions are about other bodies (the mirrored identity, the
    source), so they stay with ``net``, the network as trained (measured: asked of the fine-tuned copy,
    the consensus was 29% worse, 12.2 against 9.5 mm on 12 pose-test triplets). ``need_direct``
    False skips the direct pass (and returns None for it). Returns (n, V, 3) float64 arrays."""
    t = load_template()
    n = len(sources)
    dev = next(net.parameters()).device
    uses_prior = net.config.base == "prior"
    prior = prior or RotationPrior(identity, t)

    def run(src: np.ndarray, ident: np.ndarray, base: np.ndarray | None, mirror_only: bool = False):
        """N on the given questions and their mirror images, answers mirrored back: (given, mirrored),
        given None with ``mirror_only``."""

        def questions(x):
            return None if x is None else (t.reflect(x) if mirror_only else np.concatenate([x, t.reflect(x)]))

        def tensor(x):
            return None if x is None else torch.from_numpy(x.astype(np.float32)).to(dev)

        with torch.no_grad():
            out = net(tensor(questions(src)), tensor(questions(ident)), base=tensor(questions(base))).cpu().numpy()
        out = out.astype(np.float64)
        return (None, t.reflect(out)) if mirror_only else (out[:n], t.reflect(out[n:]))

    idents = np.broadcast_to(identity, sources.shape)
    direct, mirrored = run(sources, idents, bases if uses_prior else None, mirror_only=not need_direct)
    reverse_bases = None
    if uses_prior:  # M_init of the reverse questions: each source's body in the identity's pose
        reverse_bases = np.stack([RotationPrior(s, t).pose_like(identity) for s in sources])
    s_in_i, s_in_i_m = run(idents, sources, reverse_bases)
    s_in_i = 0.5 * (s_in_i + s_in_i_m)
    cycle = np.stack([prior.deformation_transfer(ref, src) for ref, src in zip(s_in_i, sources, strict=True)])
    return direct, DIRECT_WEIGHT * mirrored + (1.0 - 2 * DIRECT_WEIGHT) * cycle
