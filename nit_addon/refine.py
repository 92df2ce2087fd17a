"""Test-time refinement by consensus (not in the paper): several estimates of the same result,
averaged.

The network's errors are not the same when it is asked the same question in another way, so their
mean is closer to the truth than any one of them (measured in the README). For a pose source S and
an identity I, both in the canonical frame (facing -Y, pelvis at the origin):

1. **Direct**: N(S, I), the network's answer.
2. **Mirrored**: mirror both bodies left-right, ask the network, mirror the answer back. A
   mirrored body in a mirrored pose is as valid a question as the original.
3. **Cycle**: ask the network the reverse question, the source's body in the identity's pose,
   S_I = N(P, S) with P a body in that pose (also asked mirrored, and the two averaged). The
   deformation from S_I to S is then the source's own pose change, measured on its own body:
   classical deformation transfer (Sumner-Popovic) applies it to I. This is the oracle baseline of
   the evaluation, with the oracle's rest pose replaced by the network's estimate S_I. For an
   identity at rest (``at_rest``), P is the neutral body, so that the network reads no body but
   the source and the neutral one, and the identity enters through deformation transfer alone;
   for a posed identity P is the identity itself.
4. **Rig** (an identity at rest only): S_I is then the source's body at rest (half of it the
   source's own surface taken back to rest through the turns fitted from the reading:
   ``source_at_rest``, which the cycle reads too); the shipped rig's bone turns that skin it onto
   S are fitted, and the identity is skinned with them about its own joints (``skinning``); half
   of it (RIG_REST_SHARE) from both bodies taken to anny's own rest first
   (``skinning.rest_route``). The rig's rest of the source is S_I settled into the space of
   anny's bodies (``skinning.settled_rest``), which takes out an articulation no body has at rest,
   and the turns fitted from it are corrected for the error that the network's reading makes on
   average (``skinning.corrected_turns``); the cycle keeps S_I as read.

The network's result is ``(1 - w) (direct + mirrored) / 2 + w cycle``, with w = 1/2 min(1, (gate
/ d) ** GATE_POWER) and d the mean distance in mm between the network's answer (direct and
mirrored averaged) and the cycle's after a rigid alignment. One half, the most the cycle gets, was
fixed a priori; the gate lowers it where the routes disagree. Which route fails first on a body
unlike any in training decides the gate. With the identity as the reverse question's pose source
the cycle fails first (the source's rest read 18.0 mm off on extreme identities), so that cycle is
gated hard (GATE_MM, 8 mm). With the neutral body (5.4 mm off there) the direct answer fails
first, and its gate (GATE_REST_MM) was 20 mm while the network's routes carried half the
consensus or more; with the rig route's larger share it is 8 mm too. For an identity at rest the
consensus is then ``(1 - RIG_WEIGHT) network + RIG_WEIGHT rig``: the rig route's errors are
mostly not the network's (it turns each part as the source's own body at rest says, about the
identity's joints, read from its own vertices, where the network and deformation transfer place
the parts of an unusual body worst). The gates, the power and the rig's share were
chosen on the validation sets, which share no body with any test set
(``benchmarks/refine_gate.py``; the README has the table).

Where the consensus stands: rigidly on the rig route from anny's rest with the turns as fitted,
uncorrected (``anchor``), which the rig places (the identity's root posed where the source's was
fitted; placed by the corrected turns, the result stood further from the truth); the front door
then moves it halfway to where ``placement.Stance`` places it (``api._Placing``). A consensus
without a rig route (a posed identity, a source the rig does not carry) is placed by ``Stance``
alone.

Cost: four network passes, one factorisation of the source's mesh (for the reverse question's
prior), one Poisson solve on the identity's, already factorised, the rig's three fits, an inverse
skinning, the source's rest settled (five fits and inverse skinnings, 0.19 s) and its anny rest
(about 0.55 s).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from . import skinning
from .caches import LRUCache
from .geometry import mean_vertex_error_mm, procrustes_align
from .model import NIT
from .placement import to_canonical
from .prior import RotationPrior, neutral_frames_inv, polar_rotation, triangle_frames
from .template import load_template
from .tensors import device_of, to_numpy, to_tensor
from .validate import array_key, checked_result
from .weights import digest as weights_digest

CYCLE_WEIGHT = 0.5  # the cycle's share while the routes agree; direct and mirrored split the rest
# disagreement (mm) beyond which the cycle's share falls off as (gate / d)^GATE_POWER: GATE_MM for
# a posed identity (the reverse question reads it as the pose source), GATE_REST_MM for one at
# rest (the reverse question reads the neutral body)
GATE_MM = 8.0
GATE_REST_MM = 8.0
GATE_POWER = 1.0  # all chosen on validation sets (benchmarks/refine_gate.py)
# the rig route's share (``skinning``) for an identity at rest; the network's routes share the
# rest. Chosen with GATE_REST_MM on the validation sets once the bodies' joints were read from
# their own vertices (2026-12-18; ``skinning.joints``): their mean 8.40 mm at the shares before
# (gate 20 mm, rig 1/2), 8.19 with rig 0.7, 8.06 with the gate at 8 mm too (a change is taken
# where it gains 0.1 mm or more, the noise of 160 triplets); then with the robust heads for the
# source's rest 7.75 (rig 0.8: 7.81; the grid's best, 7.74, a power of 2); on nit-v7's weights
# 7.28 (rig 0.8: 7.23); with half the rig route from anny's own rest 6.92, and rig 0.8 6.77
# (2026-12-21, 160 triplets; rest shares 0 / 0.5 / 0.7 / 1 at rig 0.8: 7.23 / 6.77 / 6.78 / 7.02)
RIG_WEIGHT = 0.8
# the share of the rig route taken from anny's own rest (``skinning.anny_rest``, ``rest_route``),
# the rest from the bodies as read, in the reference pose: the two routes' errors differ (the
# one from anny's rest is better on extreme identities, worse where the source's reading is)
RIG_REST_SHARE = 0.5
# a source that the rig skins no nearer than this (mean mm, from its body at rest as the network
# reads it) is not a body the rig can carry: its rig route is left out (anny's: 2-3 mm)
RIG_MAX_RESIDUAL_MM = 15.0
# the share of a source's body at rest that is its own surface taken back to rest, the rest the
# network's reading (``source_at_rest``): the mean of the two, fixed a priori and measured
SOURCE_SURFACE_SHARE = 0.5


class Parts(NamedTuple):
    """The consensus in parts: ``combine(parts)`` is ``direct_weight * direct + others``, stood
    rigidly on ``anchor`` where it has one."""

    direct: np.ndarray  # (n, V, 3) the network's direct answers
    others: np.ndarray  # (n, V, 3) the weighted mirrored and cycle answers
    direct_weight: np.ndarray  # (n,) the direct answer's share, (1 - w) / 2
    # (n, V, 3) where each result stands (``anchor``): non-finite where it has none (a posed
    # identity, a source the rig does not carry), and ``placement.Stance`` places it instead
    anchor: np.ndarray
    # (n, V, 3) each source's build at rest (``Routes.builds``), or None (a posed identity)
    builds: np.ndarray | None = None


def consensus(
    net: NIT,
    sources: np.ndarray,
    identity: np.ndarray,
    prior: RotationPrior | None,
    bases: np.ndarray | None,
    stand: bool = True,
    correct: bool = True,
) -> np.ndarray:
    """Refined results (n, V, 3) float64 for canonical sources (n, V, 3) and one canonical identity
    (V, 3). ``prior`` is the identity's factorised RotationPrior (its solver does the deformation
    transfer), ``bases`` the sources' M_init from it (None for a network that rides on the
    source). ``stand``: as ``combine``'s."""
    return combine(consensus_parts(net, sources, identity, prior, bases, correct), stand=stand)


def combine(parts: Parts, direct: np.ndarray | None = None, stand: bool = True) -> np.ndarray:
    """The consensus from its parts, with ``direct`` (a fine-tuned network's answers) in place of
    the direct answers where given; stood on its ``anchor`` where it has one (``stand``; a
    fine-tune's target is not: it teaches the network the consensus's shape where the network
    places its answers, which ``placement.Stance`` places)."""
    d = parts.direct if direct is None else direct
    out = parts.direct_weight[:, None, None] * d + parts.others
    placed = anchored(parts) if stand else np.zeros(len(out), dtype=bool)
    if placed.any():
        out[placed] = procrustes_align(out[placed], parts.anchor[placed])
    return out


def anchored(parts: Parts) -> np.ndarray:
    """(n,) bool: which results of ``combine(parts)`` stand on their ``anchor``, where their pose
    source's pose puts them; the front door places them halfway between there and where
    ``placement.Stance`` places them (``api._Placing``), the others where ``Stance`` does."""
    return np.isfinite(parts.anchor).all(axis=(1, 2))


def anchor(r: Routes) -> np.ndarray:
    """(n, V, 3): where each refined result stands, the rig route from anny's rest with the
    source's turns as fitted (``Routes.placed``: the identity's own root put on the source's,
    turned as the fit turned it; the bodies as read where it is not finite); NaN where the rig
    route is left out. The corrected turns (``skinning.corrected_turns``) shape the result but do
    not place it: on the four validation sets (20 triplets each, a corrector fitted on 3,840
    bodies) the default stood 11.41 mm from the truth without alignment (mean of four) placed by
    them and 11.19 placed by the turns as fitted, the hard set's extreme identities 14.03 against
    12.31; the mean aligned error was 5.50 either way.

    The rig route is placed by the rig: the identity's root head posed where the source's was
    fitted. ``placement.Stance`` (the hips carried onto the source's pelvis, the turn of the body
    triangles) was made for the network's answers, which stand only roughly where they should;
    on the rig's answer it adds error. From the source's true rest (an oracle), the route from
    anny's rest stands 1.4-2.4 mm over its aligned error without alignment, 3.3-6.2 mm once
    ``Stance`` has placed it; with the network's reading, the consensus stood rigidly on it is
    12.64 mm from the truth on the source's floor against 13.67 placed by ``Stance`` (the four
    validation sets, 12 triplets each; aligned 6.92 both)."""
    if r.skinned is None:
        return np.full(r.direct.shape, np.nan)
    placed = r._replace(from_rest=r.placed)
    return np.where(r.rig_fitted[:, None, None], rig_route(placed, rest_share=1.0), np.nan)


def cycle_weight(
    answer: np.ndarray,
    cycle: np.ndarray,
    gate_mm: float = GATE_MM,
    power: float = GATE_POWER,
    most: float = CYCLE_WEIGHT,
) -> np.ndarray:
    """The cycle's share (n,) from its disagreement with the network's answer, both batched (n, V,
    3), at most ``most``. (``benchmarks/refine_gate.py`` scans gate_mm, power and most.)"""
    d = mean_vertex_error_mm(cycle, answer)
    return most * np.minimum(1.0, (gate_mm / np.maximum(d, 1e-9)) ** power)


def consensus_parts(
    net: NIT,
    sources: np.ndarray,
    identity: np.ndarray,
    prior: RotationPrior | None,
    bases: np.ndarray | None,
    correct: bool = True,
) -> Parts:
    """``consensus`` in parts (``Parts``), so that a network fine-tuned for this identity may
    replace the direct answers. The other three questions are about other bodies (the mirrored
    identity, the source), so they stay with ``net``, the network as trained (measured: asked of the
    fine-tuned copy, the consensus was 29% worse, 12.2 against 9.5 mm on 12 pose-test triplets,
    measured ungated); the gate, too, is measured on ``net``'s answers. ``correct``: whether the
    rig route corrects the sources' turns (``answers``). Arrays are float64."""
    resting = at_rest(identity)
    r = answers(net, sources, identity, prior, bases, resting, correct)
    w = cycle_weight(0.5 * (r.direct + r.mirrored), r.cycle, GATE_REST_MM if resting else GATE_MM)
    # the rig route's share, per source; the network's routes share the rest
    a = np.zeros(len(sources)) if r.skinned is None else np.where(r.rig_fitted, RIG_WEIGHT, 0.0)
    half = (1.0 - a) * 0.5 * (1.0 - w)
    others = half[:, None, None] * r.mirrored + ((1.0 - a) * w)[:, None, None] * r.cycle
    if r.skinned is not None:
        rig = np.where(r.rig_fitted[:, None, None], rig_route(r), 0.0)
        others = others + a[:, None, None] * rig
    return Parts(r.direct, others, half, anchor(r), r.builds)


# an identity whose limbs and head are each turned less than this from the neutral body's (their
# mean triangle rotation) stands in the neutral body's rest pose: anny's bodies at rest measure up
# to 9.3 degrees (extreme and dressed ones included), posed ones 39 (a walk) and more
REST_LIMB_DEG = 12.0
# but the thighs up to this: a skirt flares their surface (dressed anny bodies at rest 7-14 degrees,
# bare ones 5), and a thigh turned further moves the shin and foot with it, which the 12 degrees
# hold (no posed body of the ExtAnny sets has its thighs alone over 12); a dressed identity at rest
# taken for posed was unposed from the network's reading of it, 55-58 mm off its truth
REST_THIGH_DEG = 20.0
_REST_PARTS = ("upperarm", "forearm", "hand", "thigh", "shin", "foot")


class _RestReference(NamedTuple):
    """What ``at_rest`` and ``posed_like`` take from the template, made once per template."""

    faces: np.ndarray  # (N, 3) the sampled limb and head triangles
    group: np.ndarray  # (N,) each one's part, 0..12
    neutral_inv: np.ndarray  # (N, 3, 3) float32 inverses of the neutral body's frames
    neutral: np.ndarray  # (13718, 3) float64 the neutral body in the canonical frame
    cos_bound: np.ndarray  # (groups,) the cosine of each part's bound (REST_LIMB_DEG, ...)


_REST_REFERENCE: LRUCache[_RestReference] = LRUCache(2)  # by template, as prior's caches


def _rest_reference() -> _RestReference:
    t = load_template()

    def make() -> _RestReference:
        names = [f"{p}.{side}" for p in _REST_PARTS for side in "LR"] + ["head"]
        part = t.part_labels[t.faces[:, 0]]
        # every 8th of their 24,145 triangles: a part's mean turn from some hundreds, in 1 ms
        tri = np.flatnonzero(np.isin(part, [t.part_names.index(n) for n in names]))[::8]
        neutral = to_canonical(t.neutral.astype(np.float64))[0]
        neutral.setflags(write=False)  # handed to every reverse question
        groups = np.unique(part[tri])
        thigh = np.isin(groups, [t.part_names.index(f"thigh.{side}") for side in "LR"])
        return _RestReference(
            t.faces[tri],
            np.searchsorted(groups, part[tri]),
            neutral_frames_inv(t)[tri].astype(np.float32),
            neutral,
            np.cos(np.radians(np.where(thigh, REST_THIGH_DEG, REST_LIMB_DEG))),
        )

    return _REST_REFERENCE.get(id(t), make)


def at_rest(identity: np.ndarray) -> bool:
    """Whether a (13718, 3) canonical body stands in the neutral body's rest pose
    (REST_LIMB_DEG; the thighs REST_THIGH_DEG)."""
    ref = _rest_reference()
    frames = triangle_frames(np.asarray(identity, dtype=np.float32), ref.faces)
    turned = polar_rotation(frames @ ref.neutral_inv)
    sums = np.zeros((ref.group.max() + 1, 3, 3), dtype=np.float32)
    np.add.at(sums, ref.group, turned)
    mean = polar_rotation(sums)  # each part's mean rotation
    cos = (np.trace(mean, axis1=-2, axis2=-1) - 1.0) / 2.0
    return bool((cos >= ref.cos_bound).all())


def neutral_body() -> np.ndarray:
    """(13718, 3) float64, read-only: the template's neutral body in the canonical frame, the
    reverse question's pose source for a body at rest (and training's, ``reverse_fraction``)."""
    return _rest_reference().neutral


def posed_like(identity: np.ndarray, resting: bool | None = None) -> np.ndarray:
    """(13718, 3) float64, a body in the identity's pose for the reverse question: the neutral
    body in the canonical frame for an identity at rest (``resting``; None: ``at_rest``), else
    the identity itself."""
    if not (at_rest(identity) if resting is None else resting):
        return np.asarray(identity, dtype=np.float64)
    return neutral_body()


class Routes(NamedTuple):
    """The refinement's answers, ungated, each (n, V, 3) float64."""

    direct: np.ndarray
    mirrored: np.ndarray
    cycle: np.ndarray
    skinned: np.ndarray | None  # the rig route (``skinning``); None for a posed identity
    # (n,) whether the rig fitted each source (RIG_MAX_RESIDUAL_MM); None with skinned
    rig_fitted: np.ndarray | None = None
    # the rig route from anny's own rest (``skinning.rest_route``), non-finite where a rest could
    # not be unposed; None with skinned
    from_rest: np.ndarray | None = None
    # the same with the source's turns as fitted, uncorrected (``skinning.corrected_turns``):
    # where the result stands (``anchor``); None with skinned
    placed: np.ndarray | None = None
    # each source's build at rest (``skinning.build`` of its settled reading), which the result's
    # turn is measured from (``placement.Stance``); None with skinned
    builds: np.ndarray | None = None


def rig_route(r: Routes, rest_share: float | None = None) -> np.ndarray:
    """(n, V, 3): the rig route of ``answers``, ``rest_share`` (None: RIG_REST_SHARE) of it from
    anny's own rest where that route is finite, the rest from the bodies as read."""
    share = RIG_REST_SHARE if rest_share is None else rest_share
    ok = np.isfinite(r.from_rest).all(axis=(1, 2))[:, None, None]
    return np.where(ok, (1.0 - share) * r.skinned + share * r.from_rest, r.skinned)


def _ask(
    net: NIT, sources: np.ndarray, idents: np.ndarray, bases: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """The network on (n, V, 3) questions and their mirror images: (answers, mirrored answers
    mirrored back), each (n, V, 3) float64."""
    t = load_template()
    n, dev = len(sources), device_of(net)

    def tensor(x):
        return None if x is None else to_tensor(np.concatenate([x, t.reflect(x)]), dev)

    with torch.no_grad():
        out = to_numpy(net(tensor(sources), tensor(idents), base=tensor(bases))).astype(np.float64)
    checked_result(out, "the network's answer")
    return out[:n], t.reflect(out[n:])


def _read_in(net: NIT, pose: np.ndarray, bodies: np.ndarray) -> np.ndarray:
    """(n, V, 3) float64: each of the (n, V, 3) canonical ``bodies`` in ``pose`` (V, 3), as the
    network reads it, asked directly and mirrored (the two averaged): the reverse question."""
    t = load_template()
    bases = None
    if net.config.base == "prior":  # M_init: each body's own prior posed so
        bases = np.stack([RotationPrior(b, t).pose_like(pose) for b in bodies])
    answer, mirrored = _ask(net, np.broadcast_to(pose, bodies.shape), bodies, bases)
    return 0.5 * (answer + mirrored)


def answers(
    net: NIT,
    sources: np.ndarray,
    identity: np.ndarray,
    prior: RotationPrior | None,
    bases: np.ndarray | None,
    resting: bool | None = None,
    correct: bool = True,
) -> Routes:
    """The routes, ungated (``Routes``). ``resting``: whether the identity is at rest (None:
    ``at_rest`` tells), which picks the reverse question's pose source (``posed_like``) and
    whether the rig route runs: its reverse question then reads each source at rest, and the rig
    skins the identity's rest body. ``correct``: whether the sources' turns are corrected for the
    network's reading (``skinning.corrected_turns``, where a corrector was fitted on ``net``): not
    for a source read through a registration, whose reading errs otherwise (on 12 triplets of
    ``benchmarks/registration.py`` a foreign pose source went 8.8 -> 10.3 mm with it, while the
    same sources on the template went 5.60 -> 5.65)."""
    uses_prior = net.config.base == "prior"
    prior = prior or RotationPrior(identity, load_template())
    idents = np.broadcast_to(identity, sources.shape)
    direct, mirrored = _ask(net, sources, idents, bases if uses_prior else None)
    resting = at_rest(identity) if resting is None else resting
    # the reverse question: each source's body in the identity's pose (``posed_like``)
    s_in_i = _read_in(net, posed_like(identity, resting), sources)
    if resting:  # the source's body at rest, with half its own surface (``source_at_rest``)
        s_in_i = np.stack(
            [source_at_rest(src, read) for src, read in zip(sources, s_in_i, strict=True)]
        )
    cycle = np.stack(
        [prior.deformation_transfer(ref, src) for ref, src in zip(s_in_i, sources, strict=True)]
    )
    if not resting:
        return Routes(direct, mirrored, cycle, None)
    # the rig route: each source's bone turns from its body at rest settled into the space of
    # bodies (``skinning.settled_rest``; the cycle keeps s_in_i, its surface as read), on the
    # identity, from the bodies as read (the reference pose) and from anny's own rest
    # (``rig_route``)
    settled = [skinning.settled_rest(src, rest) for src, rest in zip(sources, s_in_i, strict=True)]
    turns = [skinning.bone_turns(src, rest) for src, rest in zip(sources, settled, strict=True)]
    # less the error that this network's reading makes on average (``skinning.corrected_turns``),
    # where the shipped corrector was fitted on it; the result still stands where the turns as
    # fitted put it (``anchor``)
    corrector = skinning.turn_corrector(weights_digest(net)) if correct else None
    fitted_turns = list(turns)
    changes = [None] * len(turns)
    if corrector is not None:
        for k, (tr, rest) in enumerate(zip(turns, settled, strict=True)):
            if not np.shares_memory(rest, s_in_i):  # settled: a body the space of bodies holds
                new = skinning.corrected_turns(tr, rest, corrector)
                if new is not tr:  # corrected (a fit that is not finite is not)
                    changes[k] = new.rotation @ np.swapaxes(tr.rotation, -1, -2)
                    turns[k] = new
    heads = skinning.joints(identity)  # once for the chunk's sources
    skinned = np.stack([skinning.skinned(identity, tr, heads) for tr in turns])
    fitted = np.array([tr.residual_mm <= RIG_MAX_RESIDUAL_MM for tr in turns])
    fitted &= np.isfinite(skinned).all(axis=(1, 2))
    own = _identity_at_anny_rest(identity)
    plain, from_rest = [], []
    for src, rest, change, tr in zip(sources, settled, changes, fitted_turns, strict=True):
        asked = (None,) if change is None else (None, change)  # one fit serves both
        routes = skinning.rest_route(src, skinning.anny_rest(rest), own, asked)
        if change is None:
            routes = [routes[0], routes[0]]
        elif not np.isfinite(routes[0]).all():  # placed by the turns as fitted all the same
            routes[0] = skinning.skinned(identity, tr, heads)
        plain.append(routes[0])
        from_rest.append(routes[1])
    builds = np.stack([skinning.build(rest) for rest in settled])
    return Routes(
        direct, mirrored, cycle, skinned, fitted, np.stack(from_rest), np.stack(plain), builds
    )


def source_at_rest(source: np.ndarray, reading: np.ndarray) -> np.ndarray:
    """(V, 3) float64: a canonical source's body at rest, the mean of the network's ``reading`` of
    it at rest and the source's own surface taken back through the rig's turns fitted from that
    reading (``skinning.unposed``): the reading's articulation either way, half the shape the
    source's own (its details, where the reading's are the network's). The reading alone where
    the rig does not carry the source (RIG_MAX_RESIDUAL_MM) or the blend cannot be undone.

    Each alone against the source's true rest (10 triplets of each validation set): the reading
    5.37 / 5.56 / 5.77 / 5.21 mm, the source unposed 4.89 / 4.63 / 6.01 / 5.56. As the rest of
    the cycle and both rig routes (30 triplets a set, the four validation sets): the default
    transfer 6.71 -> 6.59 mm aligned, 12.19 -> 11.85 without alignment (the source's own
    surface alone: 6.78 / 12.95 on 12 a set; 0.3 and 0.7 of it: 6.60 / 11.87, 6.63 / 11.96)."""
    heads = skinning.joints(reading, robust=True)  # the fit's heads for a network's reading
    turns = skinning.bone_turns(source, reading, heads=heads)
    if not turns.residual_mm <= RIG_MAX_RESIDUAL_MM:
        return reading
    own = skinning.unposed(source, turns, heads)
    if not np.isfinite(own).all():
        return reading
    return SOURCE_SURFACE_SHARE * own + (1.0 - SOURCE_SURFACE_SHARE) * reading


_ANNY_RESTS: LRUCache[skinning.AnnyRest] = LRUCache(4)  # identities at anny's rest, by array_key


def _identity_at_anny_rest(identity: np.ndarray) -> skinning.AnnyRest:
    """``skinning.anny_rest`` of an identity, made once for its transfers (70 ms)."""
    body = np.asarray(identity, dtype=np.float64)

    def make() -> skinning.AnnyRest:
        rest = skinning.anny_rest(body)
        for a in rest:
            a.setflags(write=False)  # shared by every transfer onto this identity
        return rest

    return _ANNY_RESTS.get(array_key(body), make)


def read_at_rest(net: NIT, body: np.ndarray) -> np.ndarray:
    """(13718, 3) float64: a canonical body in any pose, read at rest by the network (the reverse
    question with the neutral body as the pose source, asked directly and mirrored)."""
    return _read_in(net, neutral_body(), np.asarray(body, dtype=np.float64)[None])[0]


def unposed_identity(net: NIT, identity: np.ndarray) -> np.ndarray | None:
    """(13718, 3) float64: a canonical identity given posed, taken back to the rest pose, or None
    where the rig does not carry it (RIG_MAX_RESIDUAL_MM, or a blend it cannot undo).

    The network reads the body at rest (the reverse question, as for a source), the rig's turns
    are fitted from that reading onto the body as given (``skinning.bone_turns``), and the body
    as given is taken back through them (``skinning.unposed``): its own surface, in the rest pose
    that the network and the rig route read best. On 15 validation cases (an ExtAnny identity in
    a training pose, a source in a held-out one) the default transfer was 10.4 mm from the truth
    from the posed identity, 7.7 from it unposed, 7.9 from the network's reading itself, and 6.3
    from the identity's true rest body. The reading is settled into the space of bodies first
    (``skinning.settled_rest``), as a source's is: on the posed-identity triplets of two
    validation sets (16 each) 10.08 -> 8.75 and 7.08 -> 6.03 mm."""
    body = np.asarray(identity, dtype=np.float64)
    rest = skinning.settled_rest(body, read_at_rest(net, body))
    turns = skinning.bone_turns(body, rest)
    if not turns.residual_mm <= RIG_MAX_RESIDUAL_MM:
        return None
    out = skinning.unposed(body, turns, skinning.joints(rest, robust=True))
    return out if np.isfinite(out).all() else None
