"""The rig route of the refinement: a pose read as the shipped rig's bone turns, and put on the
identity by linear blend skinning.

Where two bodies share a rig, posing one as the other is exact. NIT is given meshes, not rigs, but
every body it reads is on the MakeHuman template (directly, or through its registration), and the
shipped rig (``assets/rig.npz``: anny's bone tree and skinning weights) skins that template, and
the shipped head regressor (``assets/head_regressor.npz``) reads a rest body's bone heads from its
own vertices (``joints``). So:

1. **The source's rest** is the network's reading of it, N(neutral, S): the refinement's reverse
   question already asks it (``refine.answers``). Its joints are read by the robust regressor (a
   heavier ridge: the network's errors are in its vertices).
2. **The bone turns** (``bone_turns``): each bone's world rotation from the rest vertices it
   dominates to the posed ones (Kabsch) as a start; then all of them and a translation by
   Gauss-Newton steps (damped) on FIT_VERTICES of the body, the posed source against the skinned
   rest. The turns are each bone's own, in the world (``_transforms`` puts each head on its
   parent's), not carried down the tree, so each vertex's derivatives are a few cross products
   (``_lever``). A fixed number of Gauss-Newton steps is a smooth function of its input: turning
   the source turns the result with it (L-BFGS with a line search, stopped before it converged,
   moved a result by up to 2.6 mm for a change of 1e-7 m in its input).
3. **The identity** at rest is skinned with those turns about its own joints (``skinned``): its
   own vertices, so its shape is kept exactly and only the pose comes from the fit.
4. **An identity given posed** is first taken back to its rest the other way round: turns fitted
   from the network's reading of it at rest, then its own vertices unskinned through them
   (``unposed``; ``refine.unposed_identity``).
5. **From anny's own rest** (``anny_rest``, ``rest_route``): the bodies at rest that NIT reads
   (the datasets', the network's, an MPFB character's) stand in anny's reference pose, which anny
   makes by turning each bone from its own rest orientation. Skinning such a body again does not
   give anny's body in the new pose (blend skinning does not compose): with the source's true rest
   the route above was 3.1-7.5 mm off on the validation sets. Each bone's rest orientation is read
   from the body's vertices (``rest_frames``, the shipped ``assets/rest_frames.npz``), the
   reference turns it implies are undone, and the source's turns are carried to the identity
   through both bodies' orientations: 2.3-4.4 mm with the true rest. The refinement takes half its
   rig route from here (``refine.RIG_REST_SHARE``).
6. **The source's rest, settled** (``settled_rest``): the network's reading of a source at rest
   carries an articulation error (each bone's fitted turn 1.9 degrees off the true rest's), which
   both rig routes carry to the identity. Taken into the space of anny's bodies in the reference
   pose (``assets/body_space.npz``) a few times, with its own surface, it is 1.0 degree off.
7. **The turns, corrected** (``corrected_turns``): what is left of the reading's error repeats
   from body to body in the same pose, so a ridge map fitted on anny bodies whose true rest is
   known (``assets/turn_corrector.npz``, ``lab.build_corrector``) takes it out of the fitted
   turns: the body bones 2.0 -> 1.5 degrees off on the hard set. It belongs to the network whose
   readings it was fitted on (``turn_corrector``).

8. **The source's build** (``build``), used by the placement, not the routes: its settled rest
   projected onto the first BUILD_COMPONENTS shape components of the space of bodies (no move
   or turn), which ``placement.Stance`` measures the source's turn from in place of the neutral
   body.

Without the network's rest (the rig's shape fitted together with the turns) the turns absorb the
build: a fit 2.4 mm from the source on pose-test, posed onto the source's own true rest body 8-17
mm off (the research log has the figures). numpy; no anny (the rig's arrays come through
``fitting.load_rig``, loaded on first use).
"""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import numpy as np

from .prior import polar_rotation, rotation_from_vector, skew, vector_from_rotation
from .template import ASSETS, read_asset

HEADS_PATH = ASSETS / "head_regressor.npz"
FRAMES_PATH = ASSETS / "rest_frames.npz"
BODY_SPACE_PATH = ASSETS / "body_space.npz"
CORRECTOR_PATH = ASSETS / "turn_corrector.npz"

# body vertices the fit compares: on 40 hard, extreme and pose-test triplets the route was 10.38 /
# 10.49 / 10.49 mm with 1,500 / 3,000 / 6,000 of them (0.11 / 0.13 / 0.22 s with the skinning)
FIT_VERTICES = 1500
# Gauss-Newton steps: the route 10.49 / 10.49 / 10.52 / 10.62 mm after 2 / 3 / 4 / 8 (on 3,000
# vertices; on the rig's own bodies 0.1 mm after 2, 0.02 after 8): more fits the rest's errors
FIT_STEPS = 3
DAMPING = 1e-3  # Levenberg's: this share of the normal matrix's mean diagonal is added to it
DOMINANT = 0.6  # a vertex belongs to a bone's Kabsch start where its weight is at least this
MIN_DOMINATED = 12  # a bone with fewer such vertices starts with its parent's rotation
# ``anny_rest``'s steps: posed back into the reference pose, a rest is 0.31 / 0.014 / 0.0005 mm off
# after 1 / 2 / 3 for the neutral body, up to 0.73 / 0.12 / 0.02 (mean) for extreme and wide ones
# after 2 / 3 / 4
REST_STEPS = 3
# ``settled_rest``'s steps: on the four validation sets (20 triplets each; the rig route from anny's
# rest alone, mm) 7.13 as read, 6.06 / 5.97 / 5.94 / 5.99 after 3 / 5 / 8 / 12 (the skinned route
# 7.74 -> 7.25 / 7.14 / 7.05 / 7.00); 0.13 / 0.19 / 0.27 s for 3 / 5 / 8
SETTLE_STEPS = 5
# a body whose own surface at rest lies further than this (mean mm over the space's vertices) from
# the space of bodies is not one it holds, and its rest is left as read: bare regular anny bodies
# 1.1-3.0 mm, extreme ones 5.6-11.1, dressed ones 7.8-14.2. Settling gains on extreme sources (the
# default transfer 16.7 -> 15.2 mm, 24 triplets) and loses a little on dressed ones (21.9 -> 22.3,
# 12), so the bound only keeps out bodies further than both
BODY_SPACE_MAX_MM = 12.0
# the most a body bone's turn is corrected, against a linear map's extrapolation: the errors it was
# fitted on (5,760 bodies, before the fourth set) were 2.0 degrees at the median, 13 at the 99th
# percentile, 23 at the 99.9th (a shoulder or pelvis bone with no vertex of its own); its largest
# correction of a bone there was 27.9, on the hard set 14.3
MAX_CORRECTION_DEG = 30.0
# where the corrector's features lie (``corrector_rms``: the root mean square of their distances
# from its fit's mean in its fit's scales): it is used in full up to the first bound and not at
# all from the second. A linear map knows nothing of poses unlike those it was fitted on: the
# corrector fitted before free turns (``poses.with_free_turns``) were among its poses read MPFB's
# walk cycle through its IK (``benchmarks/walk_cycle.py``), which turns the feet about the
# vertical and the forearm bones about their length, at 1.5-4.4, made every one of 27 walk
# triplets worse (by 1.7-56 mm) and put the default 23.4 mm from the truth, against 9.2 without
# it (one draw of 27 triplets). The one shipped, fitted on such poses too, reads the walk at
# 1.1-1.4, every validation and test set at 1.4 at most, and clothed pose sources at up to 2.2
# (which it helps: 13.1 mm against 14.8 with the bounds at 1.2 and 2.0)
CORRECTOR_RANGE = (2.0, 3.0)
# the shape components of the space of bodies that a source's build keeps (``build``): the result
# turned from the build (``placement.Stance``, over every body triangle) stood 10.68 / 10.74 mm
# from the truth without alignment with 16 / 32 of them, against 11.09 from the neutral body, 12.08
# from the settled reading itself and 10.38 from the true rest, an oracle (the default, five
# validation sets of 20 triplets)
BUILD_COMPONENTS = 16


class _RigTables(NamedTuple):
    """What the route takes from the rig, made once."""

    weights: np.ndarray  # (V, bones) float64 skinning weights
    dominated: list[np.ndarray]  # each bone's vertices (DOMINANT)
    parents: np.ndarray  # (bones,) each bone's parent, -1 for the root (bone 0)
    order: np.ndarray  # bones, parents before children
    subset: np.ndarray  # FIT_VERTICES vertex indices
    fit_weights: np.ndarray  # (FIT_VERTICES, bones) their skinning weights
    fit_below: np.ndarray  # (FIT_VERTICES, bones) their weights on each bone's subtree
    # (bones, bones): [k, j] = 1 where j is k or one of its ancestors
    ancestry: np.ndarray
    children: np.ndarray  # (bones, bones): [c, j] = 1 where j is c's parent
    head_indices: np.ndarray  # (bones, k) each head's vertices (``head_regressor.npz``)
    head_weights: np.ndarray  # (bones, k) float64, their weights (each row sums to 1)
    head_weights_robust: np.ndarray  # (bones, k) float64, under a heavier ridge


def head_weights(stored: np.ndarray) -> np.ndarray:
    """(B, k) float64 head weights from their stored float16, each row's sum put back to 1 (so that
    a head moves exactly with its body)."""
    w = np.asarray(stored, dtype=np.float64)
    return w + (1.0 - w.sum(1, keepdims=True)) / w.shape[1]


@cache
def _tables() -> _RigTables:
    # here, not at the top: the rig (and the registration's fitting module, scipy with it) is
    # loaded by the first refined transfer, not by every import of the refinement (0.13 s)
    from .fitting import load_rig

    rig = load_rig()
    z = read_asset(HEADS_PATH)
    heads = [head_weights(z[k]) for k in ("weights", "weights_robust")]
    head_indices = z["indices"].astype(np.intp)
    weights = rig.weights.double().numpy()
    parents = np.asarray(rig.parents)
    nb = len(parents)
    ancestry = np.eye(nb)
    for k in range(nb):
        j = parents[k]
        while j >= 0:
            ancestry[k, j] = 1.0
            j = parents[j]
    depth = ancestry.sum(1) - 1  # how many ancestors
    children = np.zeros((nb, nb))
    children[np.flatnonzero(parents >= 0), parents[parents >= 0]] = 1.0
    n = len(weights)
    pick = np.sort(np.random.default_rng(0).choice(n, min(FIT_VERTICES, n), replace=False))
    return _RigTables(
        weights,
        [np.flatnonzero(weights[:, k] >= DOMINANT) for k in range(nb)],
        parents,
        np.argsort(depth, kind="stable"),
        pick,
        weights[pick],
        weights[pick] @ ancestry,
        ancestry,
        children,
        head_indices,
        *heads,
    )


def joints(rest: np.ndarray, robust: bool = False) -> np.ndarray:
    """(bones, 3) float64: the rig's bone heads for a (V, 3) body at rest, each a weighted mean of
    the body's own vertices near it (``build_rig.fit_head_regressor``). It moves with the body and
    reads a body outside the rig's shape space: on held-out extreme identities 2.4 mm off, against
    4.1 through the shape space, whose hips, knees and spine were 13-19 mm off. ``robust``: under
    a heavier ridge (5.2 mm off on those), for a body read by the network: with it the rig route
    alone was 8.16 mm on 60 validation triplets, 9.20 through the shape space and 9.26 with the
    plain regressor on the network's rest bodies."""
    t = _tables()
    w = t.head_weights_robust if robust else t.head_weights
    return np.einsum("bk,bki->bi", w, np.asarray(rest, dtype=np.float64)[t.head_indices])


def _start(posed: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """(bones, 3, 3) world rotations as a start: each bone's by Kabsch of the vertices it
    dominates, rest onto posed (a bone dominating too few takes its parent's)."""
    t = _tables()
    cov = np.zeros((len(t.parents), 3, 3))
    for k, idx in enumerate(t.dominated):
        if len(idx) >= MIN_DOMINATED:
            a = rest[idx] - rest[idx].mean(0)
            cov[k] = (posed[idx] - posed[idx].mean(0)).T @ a
    world = polar_rotation(cov)  # the bones without vertices get the identity here, then:
    for k in t.order:
        if len(t.dominated[k]) < MIN_DOMINATED and t.parents[k] >= 0:
            world[k] = world[t.parents[k]]
    return world


def _posed_heads(rotation: np.ndarray, heads: np.ndarray, root: np.ndarray) -> np.ndarray:
    """(bones, 3) each bone's head posed: the root's at ``root``, each other
    on its parent's, the rest bone between them turned by the parent's world rotation. One
    product over the tree, no walk down it."""
    t = _tables()
    parent = np.where(t.parents < 0, np.arange(len(t.parents)), t.parents)
    step = (rotation[parent] @ (heads - heads[parent])[..., None])[..., 0]  # the root's: zero
    return root + t.ancestry @ step


class Turns(NamedTuple):
    """A pose as the rig's bone turns."""

    rotation: np.ndarray  # (bones, 3, 3) float64, each bone's world rotation about its head
    root: np.ndarray  # (3,) float64, where the root's head is posed (the pelvis joint)
    residual_mm: float  # mean distance of the skinned rest from the posed body (fit's vertices)


def _skin(x, weights, rotation, posed_heads, heads) -> tuple[np.ndarray, np.ndarray]:
    """(skinned vertices (n, 3), each bone's arm to each vertex (n, bones, 3): R_k (x - h_k))."""
    nb = len(rotation)
    turned = x @ np.transpose(rotation, (2, 0, 1)).reshape(3, 3 * nb)  # R_k x for every k
    arm = turned.reshape(len(x), nb, 3) - (rotation @ heads[..., None])[..., 0]
    return (weights[:, None, :] @ arm)[:, 0] + weights @ posed_heads, arm


def _lever(weights, below, arm, posed_heads) -> np.ndarray:
    """(n, bones, 3): how each vertex moves as each bone turns, dv = delta_j x lever_vj for a
    small world turn delta_j of bone j: its own arm, weighted, and the posed heads of its
    children, each weighted by the vertex's weight on that child's subtree (``below``)."""
    t = _tables()
    # [c, (j, d)]: the move of child c's posed head from its parent j's, one matrix product
    apart = t.children[:, :, None] * (posed_heads[:, None, :] - posed_heads[None, :, :])
    return weights[..., None] * arm + (below @ apart.reshape(len(apart), -1)).reshape(arm.shape)


def _cross_sum(u: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(bones, 3): sum over vertices of u_vj x r_v, for u (n, bones, 3) and r (n, 3)."""
    c = (u.reshape(len(u), -1).T @ r).reshape(-1, 3, 3)  # [j, b, c] = sum_v u_vjb r_vc
    return np.stack([c[:, 1, 2] - c[:, 2, 1], c[:, 2, 0] - c[:, 0, 2], c[:, 0, 1] - c[:, 1, 0]], -1)


def bone_turns(
    posed: np.ndarray,
    rest: np.ndarray,
    steps: int = FIT_STEPS,
    heads: np.ndarray | None = None,
    start: Turns | None = None,
) -> Turns:
    """The rig's bone turns that skin ``rest`` (V, 3, the same body at rest, about its robust
    ``joints``: it is the network's reading) onto ``posed`` (V, 3): ``steps`` damped Gauss-Newton
    steps from the Kabsch start, or from ``start`` (turns fitted to a rest near this one)."""
    t = _tables()
    posed = np.asarray(posed, dtype=np.float64)
    rest = np.asarray(rest, dtype=np.float64)
    heads = joints(rest, robust=True) if heads is None else heads  # the network's reading
    x, target = rest[t.subset], posed[t.subset]
    w, below = t.fit_weights, t.fit_below
    nb = len(t.parents)
    if start is not None:
        rotation, root = start.rotation, start.root
    else:
        rotation, root = _start(posed, rest), heads[0]
        root = root + (
            target - _skin(x, w, rotation, _posed_heads(rotation, heads, root), heads)[0]
        ).mean(0)
    for _ in range(steps):
        ph = _posed_heads(rotation, heads, root)
        v, arm = _skin(x, w, rotation, ph, heads)
        r = v - target
        u = _lever(w, below, arm, ph)  # (n, bones, 3); the Jacobian of v_v is -[u_vj]x
        grad = np.concatenate([_cross_sum(u, r).ravel(), r.sum(0)])
        m = u.reshape(len(x), -1)
        m = (m.T @ m).reshape(nb, 3, nb, 3)
        # J^T J of the turns: sum_v (u_vj . u_vi) I - u_vi u_vj^T
        jj = np.einsum("jdid->ji", m)[:, None, :, None] * np.eye(3)[None, :, None, :]
        jj = jj - np.transpose(m, (2, 1, 0, 3))  # [j, a, i, b] = m[i, a, j, b]
        h = np.zeros((3 * nb + 3, 3 * nb + 3))
        h[: 3 * nb, : 3 * nb] = jj.reshape(3 * nb, 3 * nb)
        cross = skew(u.sum(0))  # the turns against the move: [sum_v u_vj]x
        h[: 3 * nb, 3 * nb :] = cross.reshape(3 * nb, 3)
        h[3 * nb :, : 3 * nb] = cross.reshape(3 * nb, 3).T
        h[3 * nb :, 3 * nb :] = len(x) * np.eye(3)
        h[np.diag_indices_from(h)] += DAMPING * np.trace(h) / len(h)
        step = -np.linalg.solve(h, grad)
        rotation = rotation_from_vector(step[: 3 * nb].reshape(nb, 3)) @ rotation
        root = root + step[3 * nb :]
    v = _skin(x, w, rotation, _posed_heads(rotation, heads, root), heads)[0]
    return Turns(rotation, root, float(np.linalg.norm(v - target, axis=1).mean()) * 1000.0)


def skinned(rest: np.ndarray, turns: Turns, heads: np.ndarray | None = None) -> np.ndarray:
    """(V, 3) float64: a (V, 3) body at rest posed by ``turns`` about its bone ``heads`` (None:
    its own ``joints``; given, for one body posed many times), its root head (pelvis joint) where
    the fitted body's was posed."""
    t = _tables()
    rest = np.asarray(rest, dtype=np.float64)
    heads = joints(rest) if heads is None else heads
    ph = _posed_heads(turns.rotation, heads, turns.root)
    return _skin(rest, t.weights, turns.rotation, ph, heads)[0]


def unposed(posed: np.ndarray, turns: Turns, heads: np.ndarray) -> np.ndarray:
    """(V, 3) float64: the body whose ``skinned(..., turns, heads)`` is the (V, 3) ``posed`` one,
    each vertex taken back through its own blend of the bones' moves (inverse linear blend
    skinning). Its surface is the posed body's own; only the turns are undone. Non-finite where a
    vertex's blend cannot be undone (bones turned against each other)."""
    t = _tables()
    ph = _posed_heads(turns.rotation, heads, turns.root)
    blend = (t.weights @ turns.rotation.reshape(-1, 9)).reshape(-1, 3, 3)
    moved = t.weights @ (ph - (turns.rotation @ heads[..., None])[..., 0])
    y = np.asarray(posed, dtype=np.float64) - moved
    with np.errstate(all="ignore"):
        det = np.linalg.det(blend)
        ok = np.abs(det) > 1e-6
        out = np.full(y.shape, np.nan)
        out[ok] = np.linalg.solve(blend[ok], y[ok][..., None])[..., 0]
    return out


@cache
def _frames_arrays() -> dict:
    z = read_asset(FRAMES_PATH)
    return {
        "indices": z["indices"].astype(np.intp),
        "weights": z["weights"].astype(np.float64),
        "reference": z["reference"].astype(np.float64),
    }


def rest_frames(body: np.ndarray, arrays: dict | None = None) -> np.ndarray:
    """(bones, 3, 3) float64: each bone's orientation at anny's rest for a (V, 3) body in the
    reference pose (the datasets' and the network's rest; canonical axes), read from its own
    vertices (``build_rig.fit_frames_regressor``; ``arrays``: the regressor's, None: shipped)."""
    a = _frames_arrays() if arrays is None else arrays
    body = np.asarray(body, dtype=np.float64)
    near = (body - joints(body)[0])[a["indices"]]  # (bones, support, 3), about the root head
    cov = np.swapaxes(near, 1, 2) @ a["weights"]  # [b, i, c] = sum_s near[b, s, i] w[b, s, c]
    return polar_rotation(cov)


def reference_turns(frames: np.ndarray) -> np.ndarray:
    """(bones, 3, 3) float64: each bone's world turn from anny's rest to its reference pose, for a
    body in the canonical frame (anny's axes) whose bones' rest orientations are ``frames``
    (``rest_frames``): U_0^T U_c R_c^T (U: anny's reference orientations). The body's own turn
    from anny's axes is taken as none, not read from its root frame: read from the network's
    reading of a source at rest, that frame put the route 2-11 mm further off."""
    u = _frames_arrays()["reference"]
    return u[0].T @ u @ np.swapaxes(frames, -1, -2)


class _BodySpace(NamedTuple):
    kept: np.ndarray  # (k,) the template's vertices that the space is on (its first coarser level)
    mean: np.ndarray  # (k, 3) float64
    q: np.ndarray  # (3k, c) float64 orthonormal: the components, and a small move and turn
    up: object  # (V, k) scipy sparse: the template's up-sampling from those vertices


@cache
def _body_space() -> _BodySpace:
    from .template import load_template

    z = read_asset(BODY_SPACE_PATH)
    mean = z["mean"].astype(np.float64)
    basis = z["basis"].astype(np.float64)
    t = load_template()
    axes = np.eye(3)
    rigid = [np.broadcast_to(e, mean.shape) for e in axes] + [np.cross(e, mean) for e in axes]
    q, _ = np.linalg.qr(np.stack([b.ravel() for b in [*basis, *rigid]], 1))
    return _BodySpace(np.asarray(t.arrays["kept_1"], dtype=np.intp), mean, q, t.levels[1].up)


def settled_rest(posed: np.ndarray, rest: np.ndarray, steps: int = SETTLE_STEPS) -> np.ndarray:
    """(V, 3) float64: a (V, 3) body's rest as read (``rest``: the refinement's reading of it at
    rest, for the ``posed`` body), settled into the space of anny's bodies in the reference pose
    (``assets/body_space.npz``; ``build_rig.build_body_space``).

    The reading's error is an articulation as much as a shape: each bone's turn fitted from it is
    1.9 degrees off the turn fitted from the true rest (four validation sets). Each step fits the
    turns from the rest so far, takes the posed body's own surface back to rest through them
    (``unposed``), and moves it by the smooth field (the template's up-sampling) that puts its
    coarse vertices on their nearest body of the space (with any small move and turn): an
    articulation that no anny body has at rest is taken out, and the body's own surface kept.
    After SETTLE_STEPS the turns are 1.0 degree off. ``rest`` comes back as it is where the
    posed body is not one the space holds (BODY_SPACE_MAX_MM) or a blend cannot be undone."""
    space = _body_space()
    posed = np.asarray(posed, dtype=np.float64)
    given = out = np.asarray(rest, dtype=np.float64)
    turns = None
    for _ in range(steps):
        heads = joints(out, robust=True)
        # after the first fit, one step from the last turns (the rest has moved little)
        turns = bone_turns(posed, out, FIT_STEPS if turns is None else 1, heads, turns)
        own = unposed(posed, turns, heads)
        if not np.isfinite(own).all():
            return given
        coarse = own[space.kept] - space.mean
        move = _projected(coarse, space.q) - coarse
        if 1000.0 * np.linalg.norm(move, axis=1).mean() > BODY_SPACE_MAX_MM:
            return given
        out = own + space.up @ move
    return out


def build(rest: np.ndarray, components: int = BUILD_COMPONENTS) -> np.ndarray:
    """(V, 3) float64: a source's build at rest, what the space of bodies holds of its reading:
    the (V, 3) ``rest`` as read (``settled_rest``; canonical axes) put on its pelvis joint and
    projected onto the first ``components`` shape components of the space (no move or turn),
    up-sampled to the template. It is what ``placement.Stance`` turns a result from: the reading
    itself errs in how each part is turned, the neutral body in how the source is built (anny's
    builds also lean: a tip of the whole body forwards is 91% within the first 16 components).
    Non-finite where ``rest`` is."""
    from .template import load_template

    space = _body_space()
    rest = np.asarray(rest, dtype=np.float64)
    if not np.isfinite(rest).all():
        return np.full(rest.shape, np.nan)
    coarse = (rest - load_template().pelvis(rest))[space.kept] - space.mean
    return space.up @ (space.mean + _projected(coarse, space.q[:, :components]))


def _projected(coarse: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(k, 3): the (k, 3) offsets from the space's mean projected onto the orthonormal columns
    ``q`` (3k, c)."""
    return (q @ (q.T @ coarse.ravel())).reshape(coarse.shape)


class AnnyRest(NamedTuple):
    """A body taken from the reference pose to anny's own rest."""

    body: np.ndarray  # (V, 3) float64
    frames: np.ndarray  # (bones, 3, 3) float64, its bones' rest orientations (``rest_frames``)
    heads: np.ndarray  # (bones, 3) float64, its ``joints`` there


def anny_rest(ref: np.ndarray, steps: int = REST_STEPS) -> AnnyRest:
    """A (V, 3) body in anny's reference pose taken to anny's rest, the pose its skinning starts
    from. anny poses a body (local-ref) by turning each bone from its own rest orientation R_c
    (``rest_frames``): the reference pose is bone c turned by U_0^T U_c R_c^T about its head (U:
    anny's reference orientations), so a reference body posed again by the rig is not anny's
    body in that pose (linear blend skinning does not compose; the research log's rig floor).
    The reference turns are undone (``unposed``) about the rest's heads, ``steps`` times, each
    with the heads of the last."""
    ref = np.asarray(ref, dtype=np.float64)
    frames = rest_frames(ref)
    turn = reference_turns(frames)
    body = ref
    for _ in range(steps):
        heads = joints(body)
        body = unposed(ref, Turns(turn, heads[0], 0.0), heads)  # the root head stays put
    return AnnyRest(body, frames, joints(body))


def rest_route(
    source: np.ndarray,
    source_rest: AnnyRest,
    identity: AnnyRest,
    changes: tuple[np.ndarray | None, ...] = (None,),
) -> list[np.ndarray]:
    """[(V, 3) float64]: ``identity`` (at anny's rest) in the pose of ``source``, from the source's
    own anny rest: each bone's turn from its rest orientation is the same for every identity, so
    the source's turns R carry over as R R_s R_i^T (s, i: their ``rest_frames``). One body for
    each of ``changes``: None, the turns as fitted; or (bones, 3, 3) world turns put on them
    first (``corrected_turns``'s, one fit for all). Non-finite where a rest could not be
    unposed."""
    if not (np.isfinite(source_rest.body).all() and np.isfinite(identity.body).all()):
        return [np.full(identity.body.shape, np.nan) for _ in changes]
    tu = bone_turns(source, source_rest.body, heads=source_rest.heads)
    carry = source_rest.frames @ np.swapaxes(identity.frames, -1, -2)
    out = []
    for change in changes:
        rotation = tu.rotation if change is None else change @ tu.rotation
        out.append(skinned(identity.body, tu._replace(rotation=rotation @ carry), identity.heads))
    return out


class Corrector(NamedTuple):
    """A linear map from a fitted pose to the error of its turns (``corrected_turns``)."""

    bones: np.ndarray  # (k,) the rig's bones it corrects (the body's, no finger, toe or eye)
    carrier: np.ndarray  # (bones,) each rig bone's nearest ancestor, or itself, among them (in k)
    mean: np.ndarray  # (f,) float64 the features' mean and scale, as fitted
    scale: np.ndarray  # (f,)
    weights: np.ndarray  # (f + 1, 3k) float64, the ridge map (its last row the constant)
    shape_components: int  # the body space's components among the features
    digest: str  # ``weights.digest`` of the network whose readings it was fitted on


@cache
def _corrector() -> Corrector:
    from .template import AssetError

    z = read_asset(CORRECTOR_PATH)
    c = Corrector(
        z["bones"].astype(np.intp),
        z["carrier"].astype(np.intp),
        z["mean"].astype(np.float64),
        z["scale"].astype(np.float64),
        z["weights"].astype(np.float64),
        int(z["shape_components"]),
        str(z["digest"]),
    )
    k, f = len(c.bones), 3 * len(c.bones) + c.shape_components
    nb = len(_tables().parents)
    fits = (
        c.mean.shape == c.scale.shape == (f,)
        and c.weights.shape == (f + 1, 3 * k)
        and c.carrier.shape == (nb,)
        and 0 <= c.carrier.min() <= c.carrier.max() < k
        and 0 <= c.bones.min() <= c.bones.max() < nb
        and c.shape_components <= _body_space().q.shape[1]
    )
    if not fits:
        raise AssetError(
            f"NIT's asset {CORRECTOR_PATH} does not fit this rig (its arrays' shapes); reinstall "
            "NIT, or rebuild it with `python -m nit_addon.lab.build_corrector`"
        )
    return c


def turn_corrector(digest: str) -> Corrector | None:
    """The shipped corrector (``assets/turn_corrector.npz``) if it was fitted on the readings of
    the network whose ``weights.digest`` this is, else None: another network errs otherwise."""
    c = _corrector()
    return c if c.digest == digest else None


def corrector_features(rotation: np.ndarray, rest: np.ndarray, bones, components) -> np.ndarray:
    """(f,) what the corrector reads: each corrected bone's turn from its parent (the root's from
    the world) as a rotation vector, and ``components`` coefficients of the (V, 3) ``rest`` body
    in the space of bodies."""
    t = _tables()
    parent = t.parents[bones]
    base = np.where((parent >= 0)[:, None, None], rotation[np.maximum(parent, 0)], np.eye(3))
    local = vector_from_rotation(np.swapaxes(base, -1, -2) @ rotation[bones])
    space = _body_space()
    coef = space.q[:, :components].T @ (np.asarray(rest)[space.kept] - space.mean).ravel()
    return np.concatenate([local.ravel(), coef])


def corrector_z(turns: Turns, rest: np.ndarray, corrector: Corrector) -> np.ndarray:
    """(f,) ``corrector_features`` of ``turns`` and ``rest`` in the corrector's fitted scales."""
    c = corrector
    return (
        corrector_features(turns.rotation, rest, c.bones, c.shape_components) - c.mean
    ) / c.scale


def corrector_rms(z: np.ndarray, corrector: Corrector) -> float:
    """Where (f,) features ``z``, standardised by ``corrector``'s fit, lie: their root mean square
    over the features that varied in the fit (the root's turn, which no fitted body had, is left
    out: its scale is 1e-9, and a turn of 1e-7 there would read 100)."""
    live = corrector.scale > 1e-6
    return float(np.sqrt(np.mean(z[live] ** 2)))


def corrected_turns(turns: Turns, rest: np.ndarray, corrector: Corrector) -> Turns:
    """``turns`` fitted from a source's (V, 3) ``rest`` as NIT reads it (``settled_rest``), less
    the error that reading makes on average for such a pose and body (``corrector``, fitted on
    anny bodies whose true rest was known: ``lab.build_corrector``). Each body bone's turn is
    corrected in its own frame; a finger, toe or eye turns with its nearest body bone. Turns or a
    rest that are not finite, or a pose outside the range of the corrector's fit
    (CORRECTOR_RANGE), come back as they are; towards that bound the correction fades."""
    c = corrector
    if not (np.isfinite(turns.rotation).all() and np.isfinite(rest).all()):
        return turns  # a fit that failed is left out downstream (``refine``): nothing to correct
    z = corrector_z(turns, rest, c)
    lo, hi = CORRECTOR_RANGE
    share = float(np.clip((hi - corrector_rms(z, c)) / (hi - lo), 0.0, 1.0))
    if share == 0.0:
        return turns  # a pose unlike any the corrector was fitted on: it does not know its errors
    delta = share * (np.append(z, 1.0) @ c.weights).reshape(len(c.bones), 3)
    # a linear map may extrapolate far for a pose unlike any it was fitted on: each turn is capped
    size = np.linalg.norm(delta, axis=1, keepdims=True)
    delta = delta * np.minimum(1.0, np.radians(MAX_CORRECTION_DEG) / np.maximum(size, 1e-12))
    new = turns.rotation[c.bones] @ rotation_from_vector(delta)
    change = (new @ np.swapaxes(turns.rotation[c.bones], -1, -2))[c.carrier]
    return turns._replace(rotation=change @ turns.rotation)


def transfer(source: np.ndarray, source_rest: np.ndarray, identity: np.ndarray) -> np.ndarray:
    """(V, 3) float64: ``identity`` (at rest) in the pose of ``source``, whose body at rest is
    (estimated as) ``source_rest``."""
    return skinned(identity, bone_turns(source, source_rest))
