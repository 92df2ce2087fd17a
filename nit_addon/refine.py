"""Test-time refinement by consensus (not in the paper): four estimates of the same result,
averaged.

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

The result is ``(1 - w) (direct + mirrored) / 2 + w cycle``, with w = 1/2 min(1, (GATE_MM / d) **
GATE_POWER) and d the mean distance in mm between the network's answer (direct and mirrored
averaged) and the cycle's after a rigid alignment. One half, the most the cycle gets, was fixed a
priori; the gate lowers it almost everywhere, and most where the routes disagree most. Ordinary
bodies disagree by 9 to 13 mm in the median, so the cycle gets 0.3 to 0.45 there. The cycle is the
route that fails first on bodies unlike any in training, since the reverse question makes such a
body the pose source. Those bodies disagree by 15 mm in the median and up to 36 mm, which gives 0.27
down to 0.11. GATE_MM and the power were chosen on two validation sets that share no body with any
test set (``benchmarks/refine_gate.py``; the README has the table). Cost: four network passes, one
factorisation of the source's mesh (for the reverse question's prior) and one Poisson solve on the
identity's, already factorised.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from .geometry import mean_vertex_error_mm
from .model import NIT
from .prior import RotationPrior
from .template import load_template
from .tensors import device_of, to_numpy, to_tensor
from .validate import checked_result

CYCLE_WEIGHT = 0.5  # the cycle's share while the routes agree; direct and mirrored split the rest
# disagreement (mm) beyond which the cycle's share falls off as (GATE_MM / d)^GATE_POWER
GATE_MM = 8.0
GATE_POWER = 1.0  # both chosen on validation sets (benchmarks/refine_gate.py)


class Parts(NamedTuple):
    """The consensus in parts: ``combine(parts)`` is ``direct_weight * direct + others``."""

    direct: np.ndarray  # (n, V, 3) the network's direct answers
    others: np.ndarray  # (n, V, 3) the weighted mirrored and cycle answers
    direct_weight: np.ndarray  # (n,) the direct answer's share, (1 - w) / 2


def consensus(
    net: NIT,
    sources: np.ndarray,
    identity: np.ndarray,
    prior: RotationPrior | None,
    bases: np.ndarray | None,
) -> np.ndarray:
    """Refined results (n, V, 3) float64 for canonical sources (n, V, 3) and one canonical identity
    (V, 3). ``prior`` is the identity's factorised RotationPrior (its solver does the deformation
    transfer), ``bases`` the sources' M_init from it (None for a network that rides on the
    source)."""
    return combine(consensus_parts(net, sources, identity, prior, bases))


def combine(parts: Parts, direct: np.ndarray | None = None) -> np.ndarray:
    """The consensus from its parts, with ``direct`` (a fine-tuned network's answers) in place of
    the direct answers where given."""
    d = parts.direct if direct is None else direct
    return parts.direct_weight[:, None, None] * d + parts.others


def cycle_weight(
    answer: np.ndarray, cycle: np.ndarray, gate_mm: float = GATE_MM, power: float = GATE_POWER
) -> np.ndarray:
    """The cycle's share (n,) from its disagreement with the network's answer, both batched (n, V,
    3). (``benchmarks/refine_gate.py`` scans gate_mm and power.)"""
    d = mean_vertex_error_mm(cycle, answer)
    return CYCLE_WEIGHT * np.minimum(1.0, (gate_mm / np.maximum(d, 1e-9)) ** power)


def consensus_parts(
    net: NIT,
    sources: np.ndarray,
    identity: np.ndarray,
    prior: RotationPrior | None,
    bases: np.ndarray | None,
) -> Parts:
    """``consensus`` in parts (``Parts``), so that a network fine-tuned for this identity may
    replace the direct answers. The other three questions are about other bodies (the mirrored
    identity, the source), so they stay with ``net``, the network as trained (measured: asked of the
    fine-tuned copy, the consensus was 29% worse, 12.2 against 9.5 mm on 12 pose-test triplets,
    measured ungated); the gate, too, is measured on ``net``'s answers. Arrays are float64."""
    direct, mirrored, cycle = answers(net, sources, identity, prior, bases)
    w = cycle_weight(0.5 * (direct + mirrored), cycle)
    half = 0.5 * (1.0 - w)
    return Parts(direct, half[:, None, None] * mirrored + w[:, None, None] * cycle, half)


def answers(
    net: NIT,
    sources: np.ndarray,
    identity: np.ndarray,
    prior: RotationPrior | None,
    bases: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three routes, ungated: (direct, mirrored, cycle) answers, each (n, V, 3) float64."""
    t = load_template()
    n = len(sources)
    dev = device_of(net)
    uses_prior = net.config.base == "prior"
    prior = prior or RotationPrior(identity, t)

    def run(src: np.ndarray, ident: np.ndarray, base: np.ndarray | None):
        """N on the given questions and their mirror images: (answers, mirrored answers mirrored
        back)."""

        def tensor(x):
            return None if x is None else to_tensor(np.concatenate([x, t.reflect(x)]), dev)

        with torch.no_grad():
            out = to_numpy(net(tensor(src), tensor(ident), base=tensor(base))).astype(np.float64)
        checked_result(out, "the network's answer")
        return out[:n], t.reflect(out[n:])

    idents = np.broadcast_to(identity, sources.shape)
    direct, mirrored = run(sources, idents, bases if uses_prior else None)
    reverse_bases = None
    if uses_prior:  # M_init of the reverse questions: each source's body in the identity's pose
        reverse_bases = np.stack([RotationPrior(s, t).pose_like(identity) for s in sources])
    s_in_i, s_in_i_m = run(idents, sources, reverse_bases)
    s_in_i = 0.5 * (s_in_i + s_in_i_m)
    cycle = np.stack(
        [prior.deformation_transfer(ref, src) for ref, src in zip(s_in_i, sources, strict=True)]
    )
    return direct, mirrored, cycle
