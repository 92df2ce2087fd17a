"""Behind the front door: every transfer that Blender, the CLI and the benchmarks ask for. Inputs
are checked here once (``validate.body``), placed in the canonical frame (``placement``) and handed
to the prior or to the network (``inference``); results come back where the pose source stands.

Arrays are (13718, 3) metres on the template, or (19158, 3) MakeHuman / MPFB base meshes, which are
read through the shipped index map. numpy alone until the network is asked for: the geometric prior
runs where torch and scipy are not installed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from functools import cache, cached_property
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .caches import LRUCache
from .defaults import (
    DEFAULT_FINETUNE_MODE,
    DEFAULT_FINETUNE_STEPS,
    DEFAULT_GROUND,
    DEFAULT_METHOD,
    FINETUNE_MODES,
    GROUNDS,
    METHODS,
    N_BASE_MESH_VERTICES,
    N_TEMPLATE_VERTICES,
    REFINE_SEQUENCE,
    REFINE_TRANSFER,
    TRANSFER_FINETUNE_STEPS,
)
from .events import Frames, Progress
from .placement import Planting, Stance, from_canonical, to_canonical
from .prior import RotationPrior
from .sameness import SameBody
from .validate import Body, body, checked_result

if TYPE_CHECKING:
    from .model import NIT

# the last few identities' factorised priors: a clip, or transfer() again with the same target,
# factorises once. Keyed by (the identity's key, "given" or "canonical").
_PRIORS: LRUCache[RotationPrior] = LRUCache(4)
_FOLLOWERS = LRUCache(2)  # MakeHuman helper maps, per identity
# registrations of other topologies seen in this process, per topology: (the Registration, how
# near a rest pose the mesh it was made on stands, ``fitting.standing``)
_REGISTRATIONS: LRUCache[tuple] = LRUCache(8)
# a topology registered on a mesh standing less than POSED_BELOW is registered again, once, on
# the first mesh of it that stands STANDING_FROM or more (rest 0.63, T-pose 0.72, a walk 0.58,
# sitting 0.47, a deep squat -0.55 on anny bodies): read through a deep squat's registration, 12
# pose sources transferred at 24.9 mm against 11.4 through a registration at rest
POSED_BELOW, STANDING_FROM = 0.5, 0.55
_BINDINGS = LRUCache(2)  # foreign identities' vertices bound to their template bodies


class _Derived:
    """What every transfer onto one identity needs from it, made on first use and kept for the
    next transfers onto it (``_DERIVED``)."""

    def __init__(self, ident: Body):
        self.ident = ident
        self._for_network = None  # (the network, _NetworkIdentity) of the last network asked

    @cached_property
    def stance(self) -> Stance:
        # from the body in the network's frame, which faces as the neutral body does: an identity
        # turned in the scene is the same identity (from its scene frame, one turned 30 degrees
        # counted as posed, and its results lost the turn: 5.9 mm apart on average)
        return Stance(self.canonical)

    def for_network(self, net: NIT) -> _NetworkIdentity:
        """The identity as ``net`` is given it: at rest as it is; given posed, taken back to its
        rest first (``refine.unposed_identity``), where the network and the rig route read a body
        best; as given where the rig cannot carry it."""
        if self._for_network is None or self._for_network[0] is not net:
            from .refine import at_rest, unposed_identity

            made = None
            if not at_rest(self.canonical):
                rest = unposed_identity(net, self.canonical)
                if rest is not None:
                    made = _NetworkIdentity.of(to_canonical(rest)[0])
            if made is None:
                made = _NetworkIdentity(
                    self.canonical, self.stance, lambda: _prior(self.ident, self.canonical)
                )
            self._for_network = (net, made)
        return self._for_network[1]

    @cached_property
    def same(self) -> SameBody:
        return SameBody(self.ident.vertices)

    @cached_property
    def canonical(self) -> np.ndarray:
        """(13718, 3) float64: the identity in the network's frame (``to_canonical``)."""
        c = to_canonical(self.ident.vertices.astype(np.float64))[0]
        c.setflags(write=False)  # shared by every transfer onto this identity
        return c


_DERIVED: LRUCache[_Derived] = LRUCache(4)  # per identity


class _NetworkIdentity(NamedTuple):
    """The identity that the network transfers onto, in its frame."""

    canonical: np.ndarray  # (13718, 3) float64, read-only
    stance: Stance
    prior: Callable[[], RotationPrior]  # its factorised prior, made on first use

    @classmethod
    def of(cls, canonical: np.ndarray) -> _NetworkIdentity:
        canonical.setflags(write=False)
        return cls(canonical, Stance(canonical), cache(lambda: RotationPrior(canonical)))


def _prior(ident: Body, canonical: np.ndarray | None = None) -> RotationPrior:
    """The identity's prior as given, or on its canonical body (the network's frame)."""
    if canonical is None:
        return _PRIORS.get((ident.key, "given"), lambda: RotationPrior(ident.vertices))
    return _PRIORS.get((ident.key, "canonical"), lambda: RotationPrior(canonical))


def _network(model: NIT | None) -> NIT:
    if model is not None:
        return model
    from .weights import load_model

    return load_model()


def _check_choice(what: str, value: str, choices) -> None:
    if value not in choices:
        raise ValueError(f"{what} must be one of {', '.join(choices)}, got {value!r}")


def _steps(finetune_steps: int | None) -> int:
    if finetune_steps is None:
        return DEFAULT_FINETUNE_STEPS
    whole = isinstance(finetune_steps, int | np.integer) and not isinstance(finetune_steps, bool)
    if not whole or finetune_steps < 0:
        raise ValueError(
            f"finetune_steps must be a whole number, 0 or more, got {finetune_steps!r}"
        )
    return int(finetune_steps)


def _derived(ident: Body) -> _Derived:
    return _DERIVED.get(ident.key, lambda: _Derived(ident))


def _stood(out: np.ndarray, src: Body, ground: str, stance: Stance) -> np.ndarray:
    """One result placed by ``_Placing`` (its own: no clip before it)."""
    return _Placing(stance, ground)(out, src)


class _Placing:
    """Where each result of a clip stands, frame after frame: where its pose source stands
    (``Stance``: the pelvis on its pelvis, turned as it is), in the world; then for "contact"
    with the feet that the source holds on its floor held on the result's (``Planting``) and
    the lowest point on the source's (``_grounded``; ``floor=False`` leaves that to the caller,
    who knows the source's own mesh)."""

    def __init__(self, stance: Stance, ground: str, floor: bool = True):
        self.stance, self.ground, self.floor = stance, ground, floor
        self.planting = Planting() if ground == "contact" else None

    def __call__(
        self, out: np.ndarray, src: Body, anchored: bool = False, build: np.ndarray | None = None
    ) -> np.ndarray:
        """(V, 3) float64 world-space: a result in the source's own frame (``src.vertices``).
        ``anchored``: one that the refinement stood on its rig route (``refine.anchor``), which
        is then halfway between there and where ``Stance`` places it: the two placements' errors
        differ (the rig's follows the reading of the source at rest, ``Stance``'s the result's
        hips), and their mean stood on the source's floor was 12.7 mm from the truth against 13.7
        (``Stance``) and 12.6 (the rig) on the four validation sets, 17.1 against 16.9 and 18.3
        on dressed identities (``refine.anchor``). ``build``: the source's build at rest
        (``skinning.build``) that ``Stance`` turns the result from, where the refinement read
        one (``inference.Results.builds``)."""
        placed = self.stance.place(out, src.vertices, build)
        if anchored:  # two rigid motions of one body, a fraction of a degree apart: their mean
            placed = 0.5 * (placed + out)  # is one too, to within 1 - cos(turn / 2) of its size
        out = placed + src.origin
        if self.planting is not None:
            out = self.planting.place(out, src.vertices + src.origin)
        return _grounded(out, src, self.ground) if self.floor else out


def _grounded(out: np.ndarray, src: Body, ground: str) -> np.ndarray:
    """A (V, 3) world-space result stood where ``ground`` says: "contact" moves it up or down so
    that its lowest point is the pose source's (what rests on the source's floor rests on it: a
    taller identity's feet neither sink nor float); "pelvis" leaves the method's placement, the
    pelvis on the source's. Moving the source or turning it about Z moves the result alike."""
    if ground == "pelvis":
        return out
    return _on_floor(out, float(src.vertices[:, 2].min()) + float(src.origin[2]))


def _on_floor(out: np.ndarray, floor: float) -> np.ndarray:
    """A (V, 3) result (a float64 copy) moved up or down so that its lowest point is at floor."""
    out = np.array(out, dtype=np.float64)
    out[:, 2] += floor - out[:, 2].min()
    return out


def _to_identity_labels(out: np.ndarray, ident: Body) -> np.ndarray:
    """A result on a mirrored identity's own vertex labels (it was read with them swapped)."""
    if not ident.mirrored:
        return out
    from .template import load_template

    return out[..., load_template().mirror, :]


def prior_transfer(pose, identity, *, ground: str = DEFAULT_GROUND) -> np.ndarray:
    """The identity's body in the pose source's pose, by rotation-only deformation transfer (no
    network, no training). pose, identity: (13718, 3) metres on the template (the identity in any
    pose), or Bodies. Returns (13718, 3) float32 placed where the pose source is: translate it or
    turn it about Z and the result follows. The identity's factorisation is kept for the next call.
    ground: "contact" (its lowest point at the source's) or "pelvis" (``_grounded``). Raises
    ValueError on bad input (``validate.as_body``)."""
    _check_choice("ground", ground, GROUNDS)
    src = body(pose, "pose source")
    ident = body(identity, "identity target", remember=True)
    derived = _derived(ident)
    out = _stood(_prior(ident).pose_like(src.vertices), src, ground, derived.stance)
    out = derived.same.blend(out, src)
    return checked_result(_to_identity_labels(out, ident).astype(np.float32), "the prior's result")


def transfer(
    pose,
    identity,
    *,
    method: str = DEFAULT_METHOD,
    finetune_steps: int | None = None,
    refine: bool = REFINE_TRANSFER,
    finetune_reference: str | None = None,
    ground: str = DEFAULT_GROUND,
    model: NIT | None = None,
    pose_faces=None,
    identity_faces=None,
) -> np.ndarray:
    """The identity target's body in the pose source's pose.

    pose, identity: (13718, 3) arrays in metres on the template (the identity in any pose), or
    Bodies (``nit_addon.body``). The result (13718, 3) float32 sits where the pose source sits:
    translate the source or turn it about Z and the result follows. method "prior" is
    ``prior_transfer``; "network" (the default) runs the network, ``model`` or the shipped weights.
    finetune_steps None means the default, 0 (no fine-tuning: it measured no better); 50 is the
    paper's. refine: the consensus of four
    answers (``nit_addon.refine``), about 0.2 s more; with ``finetune_steps=0, refine=False`` it is
    the network's single feed-forward answer. finetune_reference: what the fine-tune's losses
    compare with (``FinetuneConfig.reference``; None: its default, the consensus). ground:
    "contact" (default: the result's lowest point at the source's, so that feet on the source's
    floor are on it) or "pelvis" (the pelvis on the source's). Either way the result is turned
    as the source is turned and its pelvis joint put on the source's (``Stance``).

    pose_faces, identity_faces: the faces ((F, 3) triangles, (F, 4) quads or polygons) of a pose
    source or identity on another mesh topology (any humanoid mesh, in metres), or a
    ``Registration`` of it; None for the template and the MakeHuman base mesh. A topology is
    registered (``register``, about 30 s) the first time it is seen in the process. With a foreign
    identity the result is on the identity's own mesh: its vertex count and order, and what the
    template lacks (clothes, hair) follows the body.
    """
    _check_choice("method", method, METHODS)
    if not isinstance(pose, Body) and np.ndim(pose) == 3:
        raise ValueError(
            f"transfer takes one pose source, (vertices, 3); got {np.shape(pose)[0]} frames: give "
            "a sequence to transfer_sequence"
        )
    foreign = {"pose_faces": pose_faces, "identity_faces": identity_faces}
    if method == "prior":
        if pose_faces is None and identity_faces is None:
            return prior_transfer(pose, identity, ground=ground)
        return transfer_sequence([pose], identity, method="prior", ground=ground, **foreign)[0]
    steps = TRANSFER_FINETUNE_STEPS if finetune_steps is None else _steps(finetune_steps)
    poses = [pose]
    return transfer_sequence(
        poses,
        identity,
        **foreign,
        finetune="frame" if steps else "none",
        finetune_steps=steps,
        refine=refine,
        finetune_reference=finetune_reference,
        ground=ground,
        model=model,
    )[0]


def transfer_sequence(poses, identity, **options) -> np.ndarray:
    """Every frame of a pose sequence with one identity: (T, 13718, 3) float32. The options are
    those of ``iter_transfer_sequence``."""
    out = None
    for event in iter_transfer_sequence(poses, identity, **options):
        if isinstance(event, Frames):
            if out is None:  # the whole result, filled chunk by chunk: never twice in memory
                out = np.empty((len(poses), *event.vertices.shape[1:]), dtype=np.float32)
            out[event.start : event.start + len(event.vertices)] = event.vertices
    return out


class _Checked(Sequence):
    """Pose frames checked as Bodies when they are read: a lazy sequence (Blender's frames,
    files) is read one chunk at a time, so that a long clip is never all in memory."""

    def __init__(self, poses: Sequence):
        self.poses = poses

    def __len__(self) -> int:
        return len(self.poses)

    def __getitem__(self, k: int) -> Body:
        return body(self.poses[k], f"pose source frame {k}")


def _pose_frames(poses) -> Sequence[Body]:
    """The frames of ``poses`` as Bodies: an array's are all checked now, before any work; a
    sequence's (of Bodies, of arrays, or one that reads its frames on access) as they are read."""
    lazy = hasattr(poses, "__len__") and hasattr(poses, "__getitem__")
    if lazy and not isinstance(poses, np.ndarray | str | bytes):
        if len(poses) == 0:
            raise ValueError("poses: expected one frame or more, got none")
        return _Checked(poses)
    arr = np.asarray(poses)
    if arr.ndim != 3 or len(arr) == 0:
        raise ValueError(f"poses: expected an array of shape (frames, 13718, 3), got {arr.shape}")
    return [body(f, f"pose source frame {k}") for k, f in enumerate(arr)]


def iter_transfer_sequence(
    poses,
    identity,
    *,
    method: str = DEFAULT_METHOD,
    finetune: str = DEFAULT_FINETUNE_MODE,
    finetune_steps: int | None = None,
    refine: bool = REFINE_SEQUENCE,
    finetune_reference: str | None = None,
    ground: str = DEFAULT_GROUND,
    model: NIT | None = None,
    chunk: int = 16,
    pose_faces=None,
    identity_faces=None,
) -> Iterator[Frames | Progress]:
    """``transfer_sequence`` as events, so that a caller (the Blender operator) can show progress,
    write frames as they come and stop between them: ``Frames(start, (n, 13718, 3) float32)`` as
    results are made, and ``Progress("fine-tune", done, total)`` after every fine-tune step.

    poses: (T, 13718, 3) metres, every frame checked before any work; or a sequence (``len`` and
    indexing) of arrays or Bodies, read a chunk at a time and checked as read, so that memory does
    not grow with the clip. finetune: "identity" fine-tunes once for the identity on up to 4
    frames of the clip, then runs every frame feed-forward (batched); "frame" fine-tunes for every
    frame (the paper); "none" is feed-forward only. finetune_steps: None is the default 50.
    refine: each frame by consensus (``nit_addon.refine``), about 0.2 s a frame more; off by
    default for sequences, which then stay within 30 ms a frame. ground: each frame's lowest point
    at its source's and each foot that the source holds on its floor held on the result
    (``Planting``; "contact", the default), or its pelvis on the source's ("pelvis"). method
    "prior" yields one frame at a time from the identity's factorised prior, and ignores the rest.
    pose_faces, identity_faces: as for ``transfer``; a clip on another topology is registered
    once and every frame read through it.
    """
    _check_choice("method", method, METHODS)
    _check_choice("finetune", finetune, FINETUNE_MODES)
    _check_choice("ground", ground, GROUNDS)
    steps = _steps(finetune_steps)
    if pose_faces is None and identity_faces is None:
        frames = _pose_frames(poses)
        ident = body(identity, "identity target", remember=True)
        yield from _template_events(
            frames, ident, method, finetune, steps, refine, finetune_reference, ground, model, chunk
        )
        return
    yield from _foreign_events(
        poses,
        identity,
        pose_faces,
        identity_faces,
        (method, finetune, steps, refine, finetune_reference, ground, model, chunk),
    )


def _template_events(
    frames,
    ident,
    method,
    finetune,
    steps,
    refine,
    reference,
    ground,
    model,
    chunk,
    floor=True,
    correct_turns=True,
):
    """Frames and progress for template bodies, placed by ``_Placing(..., ground, floor)``;
    ``correct_turns``: False for frames read through a registration (``refine.answers``)."""
    if method == "prior":
        prior, derived = _prior(ident), _derived(ident)
        same, placing = derived.same, _Placing(derived.stance, ground, floor)
        for k in range(len(frames)):
            f = frames[k]
            out = placing(prior.pose_like(f.vertices), f)
            out = _to_identity_labels(same.blend(out, f), ident)
            yield Frames(k, checked_result(out.astype(np.float32)[None], f"the prior's frame {k}"))
        return
    yield from _network_frames(
        frames,
        ident,
        finetune,
        steps,
        refine,
        reference,
        (ground, floor),
        model,
        chunk,
        correct_turns,
    )


def registration_for(verts, faces, what: str = "mesh"):
    """The Registration of a mesh of another topology, made once a process per topology; None for
    the template and the MakeHuman base mesh (``faces`` may be theirs, or None). ``faces`` may be a
    Registration, which is checked against the mesh and returned. One exception to "once": a
    topology first seen on a posed body (a crouch, arms overhead) is registered again on the first
    body of it that stands (``POSED_BELOW``, ``STANDING_FROM``), since the correspondence made on
    a posed body reads every later pose worse; never more than that."""
    from .registration import (
        Registration,
        check_mesh_vertices,
        register,
        topology_key,
        triangles,
    )

    if faces is None:
        return None
    v = check_mesh_vertices(verts.given if isinstance(verts, Body) else verts, what)
    if isinstance(faces, Registration):
        faces.check_mesh(v, what)
        return faces
    f = triangles(faces, len(v))
    if len(v) == N_BASE_MESH_VERTICES:
        return None
    if len(v) == N_TEMPLATE_VERTICES:
        from .template import load_template

        if np.array_equal(f, load_template().faces):
            return None
    from .fitting import standing

    key = topology_key(f, len(v))
    if key not in _REGISTRATIONS:
        return _REGISTRATIONS.get(key, lambda: (register(v, f), standing(v, f)))[0]
    reg, stood = _REGISTRATIONS[key]
    if stood < POSED_BELOW and (now := standing(v, f)) >= STANDING_FROM:
        # the topology was registered on a posed body (the first mesh of it seen was, say, a
        # squat): the first standing one is registered, once, and serves from then on
        reg = register(v, f)
        _REGISTRATIONS.put(key, (reg, now))
    return reg


def _registered_standing(key) -> bool:
    """Whether the topology is registered in this process on a standing body (never again)."""
    return key in _REGISTRATIONS and _REGISTRATIONS[key][1] >= POSED_BELOW


class _Read(Sequence):
    """Pose frames of another topology read as template Bodies through their registration (or
    template frames checked as Bodies), each frame's floor (its lowest point, as given) kept for
    the contact placement of its result."""

    def __init__(self, poses, reg):
        self.poses, self.reg, self.floors = poses, reg, {}

    def __len__(self) -> int:
        return len(self.poses)

    def __getitem__(self, k: int) -> Body:
        what = f"pose source frame {k}"
        raw = self.poses[k]
        if self.reg is None:
            b = body(raw, what)
            self.floors[k] = float(b.vertices[:, 2].min()) + float(b.origin[2])
            return b
        from .registration import check_mesh_vertices

        v = check_mesh_vertices(raw, what)
        self.reg.check_mesh(v, what)
        self.floors[k] = float(v[:, 2].min())
        return body(self.reg.read(v), what)


def _first_frame(poses):
    if isinstance(poses, np.ndarray):
        if poses.ndim != 3 or len(poses) == 0:
            raise ValueError(
                f"poses: expected an array of shape (frames, vertices, 3), got {poses.shape}"
            )
        return poses[0]
    if len(poses) == 0:
        raise ValueError("poses: expected one frame or more, got none")
    return poses[0]


STANDING_PROBES = 8  # frames of a foreign pose sequence looked at to register it on


def _standing_frame(poses, faces, identity=None, identity_faces=None):
    """The mesh to register the pose sequence's topology on, where it is not registered yet: of
    up to ``STANDING_PROBES`` frames spread over it, and the identity where it is on the same
    mesh (it usually stands at rest), the one nearest a rest pose (``fitting.standing``): a body
    registers best standing, and the correspondence then serves every frame."""
    from .registration import Registration, topology_key, triangles

    if faces is None or isinstance(faces, Registration):
        return poses[0]
    first = np.asarray(poses[0])
    f = triangles(faces, len(first))
    key = topology_key(f, len(first))
    if _registered_standing(key) or len(first) in (N_TEMPLATE_VERTICES, N_BASE_MESH_VERTICES):
        return poses[0]
    probes = np.unique(np.linspace(0, len(poses) - 1, STANDING_PROBES).round().astype(int))
    meshes = [poses[int(k)] for k in probes]
    if identity_faces is not None and not isinstance(identity_faces, Registration):
        given = identity.given if isinstance(identity, Body) else identity
        given = np.asarray(given)
        if (
            given.shape == first.shape
            and topology_key(triangles(identity_faces, len(given)), len(given)) == key
        ):
            meshes.append(given)
    return meshes[most_standing(meshes, f)]


def most_standing(meshes, faces) -> int:
    """The index of the mesh, of several (V, 3) with one set of faces (triangles, quads or
    polygons), that stands nearest a rest pose (``fitting.standing``: about 0.1 s a 12k mesh): the
    one to register a topology on, since a body registers best standing and its correspondence
    then serves every pose. The first where they tie (or none has landmarks)."""
    if len(meshes) == 1:
        return 0
    from .fitting import standing
    from .registration import triangles

    f = triangles(faces, len(meshes[0]))
    return int(np.argmax([standing(np.asarray(m, np.float64), f) for m in meshes]))


def _foreign_events(poses, identity, pose_faces, identity_faces, options):
    """``iter_transfer_sequence`` where a side is on another topology: frames read through the
    pose's registration, the result carried back onto the identity's own vertices, and then
    placed by ``ground`` on each frame's own floor."""
    method, finetune, steps, refine, reference, ground, model, chunk = options
    _first_frame(poses)  # the sequence's own checks
    standing = _standing_frame(poses, pose_faces, identity, identity_faces)
    pose_reg = registration_for(standing, pose_faces, "pose source")
    frames = _Read(poses, pose_reg)
    ident, _, binding = _read_foreign(identity, identity_faces, "identity target")
    # placed and planted on the frames as read; the floor is the source's own mesh's, below
    # a source read through its registration (pose_reg not None) keeps its turns as fitted
    # (``refine.answers``)
    events = _template_events(frames, ident, *options, False, correct_turns=pose_reg is None)
    for event in events:
        if isinstance(event, Progress):
            yield event
            continue
        out = event.vertices.astype(np.float64)
        if binding is not None:
            out = np.stack([binding.apply(o) for o in out])
        for j in range(len(out)):
            floor = frames.floors.pop(event.start + j)
            if ground == "contact":
                out[j] = _on_floor(out[j], floor)
        yield Frames(event.start, checked_result(out.astype(np.float32), "the result"))


def _network_frames(
    frames, ident, mode, steps, refine, reference, placed_by, model, chunk, correct_turns=True
):
    from .finetune import FinetuneConfig
    from .inference import run_chunks

    net = _network(model)
    cfg = FinetuneConfig(steps=steps)
    if reference is not None:
        cfg = FinetuneConfig(steps=steps, reference=reference)
    derived = _derived(ident)
    target = derived.for_network(net)  # a posed identity taken back to its rest
    ident_c = target.canonical
    same = derived.same  # a source that is the identity's own body comes back itself
    placing = _Placing(target.stance, *placed_by)  # (ground, floor)
    placed = {}  # frame -> (rotation back, pelvis, origin), until its result is placed

    def canonical(idx) -> np.ndarray:
        out = []
        for k in idx:
            f = frames[int(k)]
            c, back, pelvis = to_canonical(f.vertices.astype(np.float64))
            placed[int(k)] = (back, pelvis, f)
            out.append(c)
        return np.stack(out)

    for event in run_chunks(
        net,
        len(frames),
        canonical,
        ident_c,
        target.prior,
        mode,
        cfg,
        chunk,
        refine,
        correct_turns,
    ):
        if isinstance(event, Progress):
            yield event
            continue
        start, out_c, anchored, builds = event
        out = np.empty(out_c.shape, dtype=np.float64)
        for j, o in enumerate(out_c.astype(np.float64)):
            back, pelvis, f = placed.pop(start + j)
            o = from_canonical(o, back, pelvis)
            build = None if builds is None else builds[j]
            out[j] = same.blend(placing(o, f, anchored=bool(anchored[j]), build=build), f)
        out = _to_identity_labels(out, ident).astype(np.float32)
        yield Frames(
            start, checked_result(out, f"the result of frames {start}-{start + len(out) - 1}")
        )


def morph(
    pose,
    identity_a,
    identity_b,
    weights,
    *,
    ground: str = DEFAULT_GROUND,
    model: NIT | None = None,
    pose_faces=None,
    identity_a_faces=None,
    identity_b_faces=None,
) -> np.ndarray:
    """Bodies between two identities in one pose (the paper's Fig. 8): the identity codes of A and
    B are interpolated, z = (1 - w) z_A + w z_B, and decoded on the pose source. For a network
    whose offsets ride on the prior, the base is blended the same way between the prior of A and
    of B.

    pose, identity_a, identity_b: (13718, 3) metres on the template, or Bodies; weights: a sequence
    of w (0 is A, 1 is B; values outside [0, 1] extrapolate). Returns (len(weights), V, 3)
    float32, placed where the pose source is (``ground`` as for ``transfer``). Feed-forward: no
    fine-tuning. An identity given posed is taken back to its rest first, as for ``transfer``.
    pose_faces, identity_a_faces, identity_b_faces: as ``transfer``'s, for a side on another mesh
    topology; with identity A on one, the bodies are on A's own mesh (V its vertices).
    """
    _check_choice("ground", ground, GROUNDS)
    from .inference import morph_codes

    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if len(w) == 0 or not np.isfinite(w).all():
        raise ValueError("weights: expected one or more finite interpolation weights")
    src, floor, _ = _read_foreign(pose, pose_faces, "pose source")
    ids, bindings = [], []
    for x, f, n in ((identity_a, identity_a_faces, "A"), (identity_b, identity_b_faces, "B")):
        b, _, binding = _read_foreign(x, f, f"identity {n}")
        ids.append(b)
        bindings.append(binding)
    net = _network(model)
    src_c, back, pelvis = to_canonical(src.vertices.astype(np.float64))
    targets = [_derived(x).for_network(net) for x in ids]  # one given posed: at its rest
    ids_c = [x.canonical for x in targets]
    out = morph_codes(net, src_c, tuple(ids_c), tuple(x.prior for x in targets), w)
    out = from_canonical(out.astype(np.float64), back, pelvis)
    # each body stood as one between A and B at rest would be
    mixed = [(1.0 - x) * ids_c[0] + x * ids_c[1] for x in w]  # facing as the neutral body
    out = np.stack([_stood(o, src, ground, Stance(m)) for o, m in zip(out, mixed, strict=True)])
    if bindings[0] is not None:
        out = np.stack([bindings[0].apply(o) for o in out])
    if ground == "contact" and (pose_faces is not None or bindings[0] is not None):
        # on the source's own mesh's floor, as a foreign transfer stands (a source read through
        # its registration has its lowest point a few mm off its mesh's)
        out = np.stack([_on_floor(o, floor) for o in out])
    if bindings[0] is None:
        return checked_result(_to_identity_labels(out, ids[0]).astype(np.float32), "the morph")
    return checked_result(out.astype(np.float32), "the morph")


def _read_foreign(verts, faces, what: str):
    """(the template Body, the floor: its lowest point as given, the binding that carries a result
    back onto its own mesh or None) of a body on the template, the base mesh or, with ``faces``,
    another topology (registered once per topology, as ``registration_for``)."""
    reg = registration_for(verts, faces, what)
    if reg is None:
        b = body(verts, what)
        return b, float(b.vertices[:, 2].min()) + float(b.origin[2]), None
    from .registration import check_mesh_vertices

    given = check_mesh_vertices(verts, what)
    b = body(reg.read(given), what)
    binding = _BINDINGS.get(b.key + reg.key.encode(), lambda: reg.bind(given))
    return b, float(given[:, 2].min()), binding


def to_identity_mesh(result: np.ndarray, identity) -> np.ndarray:
    """A (..., 13718, 3) result on the identity's own mesh: unchanged for a template identity; for
    a 19,158-vertex MakeHuman / MPFB base mesh, all its vertices, the helpers (clothes and hair
    proxies, joint cubes) following the surface under them. The helper map is built once per
    identity. float32."""
    ident = body(identity, "identity target", remember=True)
    if not ident.is_base_mesh:
        return result
    from .makehuman import HelperFollower

    follower = _FOLLOWERS.get(ident.key, lambda: HelperFollower(ident.given))
    r = np.asarray(result)
    if r.ndim == 2:
        return follower.apply(r)
    return np.stack([follower.apply(x) for x in r])
