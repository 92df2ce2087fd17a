"""Body poses for ExtAnny: a random sampler over the main body joints with anatomical limits, and
named pose families (walk, run, squat, ...) at random strengths.

A pose is a dict {joint degree of freedom: angle in degrees} in anatomical terms (flexion positive,
abduction away from the body positive, ...), so that it is readable in meta.json and independent of
anny's axis conventions. ``pose_matrices`` turns a batch of them into anny's 'local-ref' pose
tensor.

Axis conventions, checked on anny 0.6.2 joint positions (world axes at the reference A-pose, Z up,
body facing -Y, +X the body's left):
- hip flexion -X, knee flexion +X, ankle plantar-flexion +X, spine and neck forward bend +X;
- abduction of the left limbs about -Y, of the right limbs about +Y; side bend about Y;
- shoulder horizontal adduction (across the chest) about -Z on the left, +Z on the right;
- elbow flexion about the elbow bone's own X axis; twists about each bone's own long (Y) axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

SIDES = ("L", "R")
SPINE = ("spine05", "spine04", "spine03", "spine02", "spine01")
SPINE_SHARE = (0.15, 0.2, 0.25, 0.2, 0.2)  # how a trunk bend spreads over the vertebrae

# Degree of freedom -> (lower, upper) limit in degrees. The A-pose has the arms about 43° below the
# horizontal, so shoulder abduction -45 puts the arms at the sides and +130 straight up.
LIMITS: dict[str, tuple[float, float]] = {
    "pelvis.tilt": (-20, 60),
    "spine.flex": (-25, 80),
    "spine.side": (-35, 35),
    "spine.twist": (-45, 45),
    "neck.flex": (-40, 45),
    "neck.side": (-30, 30),
    "neck.twist": (-60, 60),
}
for _s in SIDES:
    LIMITS.update(
        {
            f"shoulder.{_s}.abd": (-45, 135),
            f"shoulder.{_s}.flex": (-40, 160),
            f"shoulder.{_s}.horiz": (-30, 90),
            f"shoulder.{_s}.twist": (-60, 60),
            f"elbow.{_s}.flex": (0, 145),
            f"forearm.{_s}.twist": (-60, 60),
            f"wrist.{_s}.flex": (-60, 60),
            f"hip.{_s}.flex": (-25, 125),
            f"hip.{_s}.abd": (-20, 45),
            f"hip.{_s}.twist": (-35, 35),
            f"knee.{_s}.flex": (0, 145),
            f"ankle.{_s}.flex": (-30, 45),
        }
    )
DOFS = tuple(LIMITS)

FAMILIES = (
    "walk",
    "run",
    "squat",
    "sit",
    "kneel",
    "lunge",
    "reach",
    "arms_overhead",
    "arms_crossed",
    "kick",
    "bend",
    "twist",
)


def _rotvec_to_matrix(v: np.ndarray) -> np.ndarray:
    """(3,) rotation vector in radians -> (3, 3) matrix (Rodrigues)."""
    theta = float(np.linalg.norm(v))
    if theta < 1e-12:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * (kx @ kx)


# The shoulder girdle (clavicle and shoulder blade), apart from DOFS so that the poses drawn
# without it stay as they were: a pose holds these keys only where ``with_girdle`` gave them.
# Elevation lifts the shoulder joint, protraction brings it forward; each is shared between the
# clavicle and shoulder01 bones (GIRDLE_SHARE), as MPFB's T-poses turn them (10 and 8 degrees).
GIRDLE_LIMITS: dict[str, tuple[float, float]] = {}
for _s in SIDES:
    GIRDLE_LIMITS.update({f"girdle.{_s}.elev": (-10, 35), f"girdle.{_s}.protract": (-20, 25)})
GIRDLE_DOFS = tuple(GIRDLE_LIMITS)
GIRDLE_SHARE = (("clavicle", 0.55), ("shoulder01", 0.45))


# Turns that the anatomical DOFS hold still and real rigs' poses make: MPFB's walk cycle through
# its IK turns each foot about the vertical and each arm bone about its own length by tens of
# degrees (``benchmarks/walk_cycle.py``), which no pose drawn from DOFS does. Apart from DOFS, like
# the girdle, so that the poses drawn without them stay as they were; a pose holds these keys only
# where ``with_free_turns`` gave them. Each turns one bone (FREE_BONES: the bone, and the axis in
# its own rest frame, or "world" Z for the foot's turn about the vertical), after the anatomical
# turns of that bone in ``pose_matrices``' order (so the foot's yaw acts before its flexion, which
# stays about world X), with no left/right sign: +ankle.L.yaw turns the left toes out, +ankle.R.yaw
# the right ones in (the ranges are symmetric, so the draws are too).
FREE_LIMITS: dict[str, tuple[float, float]] = {}
FREE_BONES: dict[str, tuple[str, int | str]] = {}
for _s in SIDES:
    for _dof, _lim, _bone, _axis in (
        ("ankle.{}.yaw", (-35, 35), "foot.{}", "world"),
        ("ankle.{}.roll", (-25, 25), "foot.{}", 1),
        ("knee.{}.twist", (-25, 25), "lowerleg01.{}", 1),
        ("shoulder.{}.roll", (-60, 60), "upperarm01.{}", 1),
        ("forearm.{}.roll", (-60, 60), "lowerarm01.{}", 1),
        ("wrist.{}.dev", (-30, 30), "wrist.{}", 2),
        ("wrist.{}.twist", (-45, 45), "wrist.{}", 1),
    ):
        FREE_LIMITS[_dof.format(_s)] = _lim
        FREE_BONES[_dof.format(_s)] = (_bone.format(_s), _axis)
FREE_DOFS = tuple(FREE_LIMITS)
FREE_RATE = 0.6  # the share of FREE_DOFS that a pose given them turns, each anywhere in its range


def clip_to_limits(pose: dict[str, float]) -> dict[str, float]:
    out = {k: float(np.clip(pose.get(k, 0.0), *LIMITS[k])) for k in DOFS}
    out |= {k: float(np.clip(pose[k], *GIRDLE_LIMITS[k])) for k in GIRDLE_DOFS if k in pose}
    return out | {k: float(np.clip(pose[k], *FREE_LIMITS[k])) for k in FREE_DOFS if k in pose}


def with_free_turns(pose: dict[str, float], rng: np.random.Generator) -> dict[str, float]:
    """The pose with FREE_RATE of FREE_DOFS turned, each uniformly in its range (the others held
    at 0). Draws from ``rng`` only."""
    out = dict(pose)
    for k, (lo, hi) in FREE_LIMITS.items():
        turned = rng.random() < FREE_RATE
        out[k] = rng.uniform(lo, hi) if turned else 0.0
    return clip_to_limits(out)


def arm_elevation(pose: dict[str, float], side: str) -> float:
    """Degrees the upper arm is raised from hanging at the side (90: level, 180: straight up),
    roughly, from its abduction (-45 hangs, 45 is level) and flexion (90 is level forward)."""
    return max(pose.get(f"shoulder.{side}.abd", 0.0) + 45.0, pose.get(f"shoulder.{side}.flex", 0.0))


def with_girdle(pose: dict[str, float], rng: np.random.Generator) -> dict[str, float]:
    """The pose with its shoulder girdle moved as a body moves it: raised with the arm (a third
    of the arm's elevation above 30 degrees: 20 at level, as MPFB's T-pose; the shoulder-blade
    rhythm), brought forward as the arm crosses the chest, and a shrug or a brace of its own
    (about 7 degrees either way). Draws from ``rng`` only."""
    out = dict(pose)
    for s in SIDES:
        up = max(0.0, arm_elevation(pose, s) - 30.0) / 3.0
        across = 0.25 * pose.get(f"shoulder.{s}.horiz", 0.0) + 0.1 * pose.get(
            f"shoulder.{s}.flex", 0.0
        )
        out[f"girdle.{s}.elev"] = up + rng.normal(0.0, 7.0)
        out[f"girdle.{s}.protract"] = across + rng.normal(0.0, 7.0)
    return clip_to_limits(out)


@dataclass(frozen=True)
class BonePose:
    """A pose given bone by bone, as MPFB's pose library stores one (``mpfb_poses``): XYZ Euler
    angles in radians in each anny bone's own rest frame, the other bones at rest. It has no
    anatomical degrees of freedom; ``pose_matrices`` poses it exactly."""

    source: str
    euler: dict[str, tuple[float, float, float]]

    def to_json(self) -> dict:
        return {
            "source": self.source,
            "bone_euler_xyz": {k: list(v) for k, v in self.euler.items()},
        }


def euler_xyz(angles) -> np.ndarray:
    """Blender's XYZ Euler (radians) -> (3, 3): X applied first, then Y, then Z."""
    out = np.eye(3)
    for k, a in enumerate(angles):
        c, s = np.cos(a), np.sin(a)
        r = np.eye(3)
        i, j = ((1, 2), (2, 0), (0, 1))[k]
        r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
        out = r @ out
    return out


def _in_world(frame: np.ndarray, angles) -> np.ndarray:
    """(3, 3): an XYZ Euler turn in a bone's rest frame (columns: its axes in world space) as the
    world-axis rotation that anny's 'local-ref' pose takes, B R B^T."""
    return frame @ euler_xyz(angles) @ frame.T


def pose_matrices(
    poses: list[dict[str, float] | BonePose], bone_labels: list[str], reference_orientations
) -> torch.Tensor:
    """Anatomical poses -> anny 'local-ref' pose tensor (B, n_bones, 4, 4) float32.

    reference_orientations: anny's (n_bones, 3, 3) reference bone orientations (columns are the
    bone's axes in world space), which give the elbow hinge and the twist axes. A ``BonePose``'s
    rotation R in a bone's rest frame B is B R B^T in the world axes that 'local-ref' takes.
    """
    ref = np.asarray(reference_orientations, dtype=np.float64)
    idx = {b: i for i, b in enumerate(bone_labels)}
    ex, ey, ez = np.eye(3)
    out = np.tile(np.eye(4), (len(poses), len(bone_labels), 1, 1))

    def axis(bone: str, k: int) -> np.ndarray:
        return ref[idx[bone]][:, k]

    for n, pose in enumerate(poses):
        if isinstance(pose, BonePose):
            for bone, angles in pose.euler.items():
                out[n, idx[bone], :3, :3] = _in_world(ref[idx[bone]], angles)
            continue
        p = clip_to_limits(pose)
        rot: dict[
            str, list[np.ndarray]
        ] = {}  # bone -> rotation vectors (radians), applied in order

        def add(bone: str, ax: np.ndarray, deg: float, rot: dict = rot) -> None:
            rot.setdefault(bone, []).append(np.radians(deg) * ax)

        add("root", ex, p["pelvis.tilt"])  # tilts the whole body about the pelvis; legs follow
        for bone, share in zip(SPINE, SPINE_SHARE, strict=True):
            add(bone, ex, share * p["spine.flex"])
            add(bone, ey, share * p["spine.side"])
            add(bone, ez, share * p["spine.twist"])
        for bone, share in (("neck01", 0.6), ("neck02", 0.4)):
            add(bone, ex, share * p["neck.flex"])
            add(bone, ey, share * p["neck.side"])
            add(bone, ez, share * p["neck.twist"])
        for s in SIDES:
            out_sign = -1.0 if s == "L" else 1.0  # abduction axis sign: left limbs -Y, right +Y
            add(f"upperarm01.{s}", ex, -p[f"shoulder.{s}.flex"])
            add(f"upperarm01.{s}", ey, out_sign * p[f"shoulder.{s}.abd"])
            add(f"upperarm01.{s}", ez, out_sign * p[f"shoulder.{s}.horiz"])
            add(f"upperarm02.{s}", axis(f"upperarm02.{s}", 1), out_sign * p[f"shoulder.{s}.twist"])
            add(f"lowerarm01.{s}", axis(f"lowerarm01.{s}", 0), p[f"elbow.{s}.flex"])
            add(f"lowerarm02.{s}", axis(f"lowerarm02.{s}", 1), out_sign * p[f"forearm.{s}.twist"])
            add(f"wrist.{s}", axis(f"wrist.{s}", 0), p[f"wrist.{s}.flex"])
            add(f"upperleg01.{s}", ex, -p[f"hip.{s}.flex"])
            add(f"upperleg01.{s}", ey, out_sign * p[f"hip.{s}.abd"])
            add(f"upperleg02.{s}", axis(f"upperleg02.{s}", 1), out_sign * p[f"hip.{s}.twist"])
            add(f"lowerleg01.{s}", ex, p[f"knee.{s}.flex"])
            add(f"foot.{s}", ex, p[f"ankle.{s}.flex"])
        for dof, (bone, k) in FREE_BONES.items():
            if dof in p:
                add(bone, ez if k == "world" else axis(bone, k), p[dof])
        for bone, vecs in rot.items():
            r = np.eye(3)
            for v in vecs:
                r = r @ _rotvec_to_matrix(v)
            out[n, idx[bone], :3, :3] = r
        for s in SIDES:
            if f"girdle.{s}.elev" not in p:
                continue
            up = 1.0 if s == "L" else -1.0  # elevation about each bone's own Z, protraction X
            protract, elev = p[f"girdle.{s}.protract"], p[f"girdle.{s}.elev"]
            for bone, share in GIRDLE_SHARE:
                k = idx[f"{bone}.{s}"]
                turn = np.radians([share * protract, 0.0, share * up * elev])
                out[n, k, :3, :3] = _in_world(ref[k], turn)
    return torch.from_numpy(out.astype(np.float32))


def random_pose(rng: np.random.Generator) -> dict[str, float]:
    """Independent joint angles: a third of the joints anywhere in their range, the rest near
    neutral."""
    pose = {}
    for k, (lo, hi) in LIMITS.items():
        if rng.random() < 1 / 3:
            pose[k] = rng.uniform(lo, hi)
        else:
            pose[k] = rng.normal(0.0, 0.12 * (hi - lo))
    return clip_to_limits(pose)


def _gait(phase: float, hip_amp: float, knee_amp: float, knee_base: float, arm_amp: float) -> dict:
    """Left and right legs and arms of a walk or run cycle at a phase in radians."""
    p = {}
    for s, off in (("L", 0.0), ("R", np.pi)):
        ph = phase + off
        p[f"hip.{s}.flex"] = hip_amp * np.sin(ph)
        # the knee bends most in the swing, a quarter cycle before the hip peaks forward
        p[f"knee.{s}.flex"] = knee_base + knee_amp * max(0.0, np.sin(ph + np.pi / 2)) ** 2
        p[f"ankle.{s}.flex"] = 10 * np.sin(ph - np.pi / 4)
        p[f"shoulder.{s}.flex"] = -arm_amp * np.sin(ph)  # arms swing against the legs
    return p


def family_pose(
    family: str,
    rng: np.random.Generator,
    strength: float | None = None,
    phase: float | None = None,
    jitter: float = 3.0,
) -> dict[str, float]:
    """A pose of a named family at a strength in [0.4, 1] (random if None), with ``jitter``
    degrees (standard deviation) of noise on every joint. Walk and run take a gait phase in
    radians (random if None); a smooth cycle needs jitter=0."""
    s = rng.uniform(0.4, 1.0) if strength is None else strength
    ph = rng.uniform(0, 2 * np.pi) if phase is None else phase
    side, other = ("L", "R") if rng.random() < 0.5 else ("R", "L")
    sgn = 1.0 if side == "L" else -1.0
    arms_down = {f"shoulder.{x}.abd": -35.0 for x in SIDES}
    p: dict[str, float]
    if family == "walk":
        p = {**arms_down, **_gait(ph, 28 * s, 45 * s, 5, 22 * s), "spine.twist": 6 * s * np.sin(ph)}
        p |= {f"elbow.{x}.flex": 15 + 10 * s for x in SIDES}
    elif family == "run":
        p = {
            **_gait(ph, 50 * s, 95 * s, 15, 45 * s),
            "spine.flex": 12 * s,
            "spine.twist": 10 * s * np.sin(ph),
        }
        p |= {f"shoulder.{x}.abd": -30.0 for x in SIDES} | {
            f"elbow.{x}.flex": 80 + 15 * s for x in SIDES
        }
    elif family == "squat":
        p = {"spine.flex": 10 + 20 * s}
        for x in SIDES:
            p |= {
                f"hip.{x}.flex": 40 + 70 * s,
                f"knee.{x}.flex": 50 + 80 * s,
                f"ankle.{x}.flex": -10 - 20 * s,
                f"hip.{x}.abd": 10 + 10 * s,
                f"shoulder.{x}.flex": 40 + 50 * s,
                f"shoulder.{x}.abd": -30,
                f"elbow.{x}.flex": 10,
            }
    elif family == "sit":
        p = {"spine.flex": 5 * s}
        for x in SIDES:
            p |= {
                f"hip.{x}.flex": 60 + 30 * s,
                f"knee.{x}.flex": 60 + 35 * s,
                f"shoulder.{x}.abd": -35,
                f"shoulder.{x}.flex": 15 + 15 * s,
                f"elbow.{x}.flex": 25 + 20 * s,
                f"hip.{x}.abd": 5,
            }
    elif family == "kneel":
        p = {
            f"hip.{side}.flex": 60 + 30 * s,
            f"knee.{side}.flex": 60 + 35 * s,
            "pelvis.tilt": 5 * s,
            f"hip.{other}.flex": -5 + 10 * s,
            f"knee.{other}.flex": 60 + 45 * s,
            f"ankle.{other}.flex": 35 * s,
        }
        p |= {f"shoulder.{x}.abd": -30 for x in SIDES} | {
            f"shoulder.{x}.flex": 25 + 15 * s for x in SIDES
        }
        p |= {f"elbow.{x}.flex": 30 for x in SIDES}
    elif family == "lunge":
        p = {
            f"hip.{side}.flex": 50 + 40 * s,
            f"knee.{side}.flex": 50 + 45 * s,
            f"hip.{other}.flex": -20 * s,
            f"knee.{other}.flex": 15 + 35 * s,
            f"ankle.{other}.flex": 20 * s,
        }
        # hands forward of the raised thigh, not through it
        p |= {f"shoulder.{x}.abd": -25 for x in SIDES} | {
            f"shoulder.{x}.flex": 20 + 10 * s for x in SIDES
        }
    elif family == "reach":
        p = {
            f"shoulder.{other}.abd": -20,
            f"shoulder.{side}.flex": 70 + 80 * s,
            f"shoulder.{side}.abd": 30 * s,
            f"elbow.{side}.flex": 15 * (1 - s),
            "spine.side": -sgn * 8 * s,
            "spine.twist": -sgn * 15 * s,
            "spine.flex": 15 * s,
        }
    elif family == "arms_overhead":
        p = {"neck.flex": -10 * s}
        p |= {f"shoulder.{x}.abd": 60 + 70 * s for x in SIDES} | {
            f"shoulder.{x}.flex": 15 * s for x in SIDES
        }
        p |= {f"elbow.{x}.flex": 30 * (1 - s) for x in SIDES}
    elif family == "arms_crossed":
        p = {}
        for x in SIDES:
            # internal rotation of the upper arm swings the bent forearms across the chest; the arm
            # on `side` reaches further forward so that its forearm lies over the other one
            front = 15.0 if x == side else 0.0
            p |= {
                f"shoulder.{x}.abd": -30,
                f"shoulder.{x}.flex": 25 + 10 * s + front,
                f"shoulder.{x}.horiz": 10 + 5 * s,
                f"elbow.{x}.flex": 85 + 10 * s - front / 2,
                f"shoulder.{x}.twist": -(30 + 15 * s) + front,
            }
    elif family == "kick":
        p = {
            f"hip.{side}.flex": 40 + 60 * s,
            f"knee.{side}.flex": 30 * (1 - s),
            f"knee.{other}.flex": 10,
            "spine.flex": -10 * s,
            f"ankle.{side}.flex": 30 * s,
        }
        p |= {f"shoulder.{x}.abd": 10 + 30 * s for x in SIDES}
    elif family == "bend":
        # the pelvis tips forward and the hips extend back, so the legs stay upright
        tilt = 15 + 35 * s
        p = {
            "pelvis.tilt": tilt,
            "spine.flex": 20 + 30 * s,
            "neck.flex": -20 * s,
            "spine.side": rng.uniform(-10, 10),
        }
        for x in SIDES:
            p |= {
                f"hip.{x}.flex": tilt,
                f"knee.{x}.flex": 10 * s,
                f"shoulder.{x}.flex": 30 + 40 * s,
                f"shoulder.{x}.abd": -35,
            }
    elif family == "twist":
        d = 1.0 if rng.random() < 0.5 else -1.0
        p = {
            "spine.twist": d * (20 + 25 * s),
            "neck.twist": d * (15 + 35 * s),
            "spine.side": d * 5 * s,
        }
        p |= {f"shoulder.{x}.abd": -20 for x in SIDES}
        p |= {"shoulder.L.flex": -d * 25 * s, "shoulder.R.flex": d * 25 * s}
        p |= {f"elbow.{x}.flex": 30 + 30 * s for x in SIDES}
    else:
        raise ValueError(f"unknown pose family {family!r}; known: {', '.join(FAMILIES)}")
    noise = {k: rng.normal(0.0, jitter) for k in DOFS}
    return clip_to_limits({k: p.get(k, 0.0) + noise[k] for k in DOFS})


def planted_walk(cycle: np.ndarray, repeats: int = 3) -> np.ndarray:
    """A gait cycle posed in place (pelvis at the origin, as anny poses) made a walk that plants
    its feet: (T, 13718, 3) repeated ``repeats`` times and moved over the floor, frame by frame, so
    that the foot lower at each frame stays where it was at the frame before. float64."""
    from ..placement import feet

    clip = np.concatenate([cycle] * repeats).astype(np.float64)
    xy, low = feet(clip)
    shift = np.zeros((len(clip), 2))
    for k in range(1, len(clip)):
        s = int(np.argmin(low[k]))
        shift[k] = shift[k - 1] - (xy[k, s] - xy[k - 1, s])
    clip[:, :, :2] += shift[:, None, :]
    return clip


# Poses at the edges of the joint ranges, harder than the families at full strength: a share of
# the training poses (pose set "mixed"). Each is near its limits on purpose. Frozen in this order,
# so that `make data` rebuilds the sets that the shipped weights trained on: "hands_to_head" was
# called arms_folded until 2026-12-21 (it lifts the hands to the ears; it intersects most bodies
# and was always re-sampled).
HARD_FAMILIES = (
    "overhead",
    "overhead_forward",
    "deep_squat",
    "kneel_upright",
    "seiza",
    "cross_legged",
    "kick_high",
    "twist_bend",
    "hands_to_head",
    "stride",
    "sprint",
    "lean_back",
)
# The hard validation set's families (pose set "hard"), each once and all held out: the hard
# families with the forearms folded across the chest in place of hands to the head.
VALIDATION_FAMILIES = tuple("arms_folded" if f == "hands_to_head" else f for f in HARD_FAMILIES)


def hard_pose(family: str, rng: np.random.Generator) -> dict[str, float]:
    """A pose of a hard family (``HARD_FAMILIES`` or ``VALIDATION_FAMILIES``) at a random
    strength in [0.8, 1], with 4 degrees of jitter on every joint."""
    s = rng.uniform(0.8, 1.0)
    side, other = ("L", "R") if rng.random() < 0.5 else ("R", "L")
    d = 1.0 if rng.random() < 0.5 else -1.0
    p: dict[str, float] = {}
    if family == "overhead":  # arms straight up by abduction, the head back
        p = {"neck.flex": -25 * s, "spine.flex": -10 * s}
        p |= {f"shoulder.{x}.abd": 115 + 20 * s for x in SIDES}
        p |= {f"shoulder.{x}.flex": rng.uniform(0, 30) for x in SIDES}
        p |= {f"elbow.{x}.flex": rng.uniform(0, 25) for x in SIDES}
    elif family == "overhead_forward":  # arms straight up by flexion, hands together
        p = {"spine.flex": -15 * s}
        p |= {f"shoulder.{x}.flex": 140 + 20 * s for x in SIDES}
        p |= {f"shoulder.{x}.abd": rng.uniform(-10, 20) for x in SIDES}
        p |= {f"shoulder.{x}.twist": rng.uniform(-40, 40) for x in SIDES}
    elif family == "deep_squat":  # heels down, hips below the knees, arms forward for balance
        p = {"spine.flex": 30 + 25 * s, "neck.flex": -20 * s, "pelvis.tilt": 10 * s}
        for x in SIDES:
            p |= {
                f"hip.{x}.flex": 105 + 20 * s,
                f"knee.{x}.flex": 125 + 20 * s,
                f"ankle.{x}.flex": -25 - 5 * s,
                f"hip.{x}.abd": 20 + 20 * s,
                f"hip.{x}.twist": 15 * s * (1 if x == "L" else -1),
                f"shoulder.{x}.flex": 60 + 30 * s,
                f"shoulder.{x}.abd": -20,
                f"elbow.{x}.flex": rng.uniform(0, 60),
            }
    elif family == "kneel_upright":  # on both knees, thighs upright, feet pointed back
        p = {"spine.flex": rng.uniform(-10, 15)}
        for x in SIDES:
            p |= {
                f"hip.{x}.flex": rng.uniform(-5, 25),
                f"knee.{x}.flex": 85 + 15 * s,
                f"ankle.{x}.flex": 35 + 10 * s,
                f"shoulder.{x}.abd": rng.uniform(-40, 60),
                f"elbow.{x}.flex": rng.uniform(0, 100),
            }
    elif family == "seiza":  # sitting on the heels
        p = {"spine.flex": 10 * s}
        for x in SIDES:
            p |= {
                f"hip.{x}.flex": 70 + 20 * s,
                f"knee.{x}.flex": 135 + 10 * s,
                f"ankle.{x}.flex": 40 + 5 * s,
                f"shoulder.{x}.abd": -40,
                f"shoulder.{x}.flex": 30 + 10 * s,
                f"elbow.{x}.flex": 50 + 30 * s,
            }
    elif family == "cross_legged":  # sitting, the thighs spread and turned out, the shins crossed
        p = {"spine.flex": 15 + 15 * s}
        for x in SIDES:
            p |= {
                f"hip.{x}.flex": 75 + 20 * s,
                f"hip.{x}.abd": 35 + 10 * s,
                f"hip.{x}.twist": -(25 + 10 * s),
                f"knee.{x}.flex": 120 + 20 * s,
                f"shoulder.{x}.abd": -35,
                f"shoulder.{x}.flex": 20 + 20 * s,
                f"elbow.{x}.flex": 40 + 30 * s,
            }
    elif family == "kick_high":
        p = {
            f"hip.{side}.flex": 105 + 20 * s,
            f"knee.{side}.flex": rng.uniform(0, 15),
            f"ankle.{side}.flex": 30 * s,
            f"knee.{other}.flex": 10 + 15 * s,
            f"hip.{other}.flex": 10 * s,
            "spine.flex": -15 * s,
            "pelvis.tilt": -10 * s,
        }
        p |= {f"shoulder.{x}.abd": 30 + 40 * s for x in SIDES}
        p |= {f"elbow.{x}.flex": 30 + 40 * s for x in SIDES}
    elif family == "twist_bend":  # the trunk turned and bent to the side at once
        p = {
            "spine.twist": d * (35 + 10 * s),
            "spine.side": (1 if rng.random() < 0.5 else -1) * (25 + 10 * s),
            "spine.flex": rng.uniform(-15, 30),
            "neck.twist": d * (30 + 30 * s),
            "neck.side": rng.uniform(-30, 30),
        }
        p |= {f"shoulder.{x}.abd": rng.uniform(-40, 90) for x in SIDES}
        p |= {f"shoulder.{x}.flex": rng.uniform(-30, 90) for x in SIDES}
        p |= {f"elbow.{x}.flex": rng.uniform(0, 120) for x in SIDES}
    elif family == "arms_folded":  # the forearms level and crossed in front of the chest
        # (held a hand's breadth off it: any nearer, the hands go through the chest, 20-49 mm on
        # anny bodies; this clears the widest bodies of the hard set)
        for x in SIDES:
            front = 20.0 if x == side else 0.0  # this forearm crosses over the other one
            p |= {
                f"shoulder.{x}.abd": -13,
                f"shoulder.{x}.flex": 36 + 15 * s + front,
                f"shoulder.{x}.horiz": 14 + 8 * s,
                f"shoulder.{x}.twist": -(50 + 10 * s),
                f"elbow.{x}.flex": 69 + 8 * s - front / 3,
            }
    elif family == "hands_to_head":  # the hands lifted to the ears, elbows up
        for x in SIDES:
            front = 15.0 if x == side else 0.0
            p |= {
                f"shoulder.{x}.abd": -25,
                f"shoulder.{x}.flex": 70 + 10 * s + front,
                f"shoulder.{x}.horiz": 15 + 10 * s,
                f"elbow.{x}.flex": 95 + 10 * s - front / 2,
            }
    elif family == "stride":  # the longest walking step, both feet on the ground
        p = {f"shoulder.{x}.abd": -35.0 for x in SIDES}
        p |= {
            f"hip.{side}.flex": 35 + 10 * s,
            f"knee.{side}.flex": 5 + 10 * s,
            f"ankle.{side}.flex": -15 * s,
            f"hip.{other}.flex": -(15 + 10 * s),
            f"knee.{other}.flex": 10 + 15 * s,
            f"ankle.{other}.flex": 20 * s,
            f"shoulder.{side}.flex": -30 * s,
            f"shoulder.{other}.flex": 35 * s,
            "spine.twist": (1 if side == "L" else -1) * 8 * s,
        }
        p |= {f"elbow.{x}.flex": 15 + 15 * s for x in SIDES}
    elif family == "sprint":  # the run's flight phase at full stretch
        p = {"spine.flex": 20 * s, "spine.twist": (1 if side == "L" else -1) * 15 * s}
        p |= {
            f"hip.{side}.flex": 80 + 25 * s,
            f"knee.{side}.flex": 100 + 30 * s,
            f"hip.{other}.flex": -(15 + 10 * s),
            f"knee.{other}.flex": 30 + 30 * s,
            f"ankle.{other}.flex": 35 * s,
            f"shoulder.{side}.flex": -(40 + 20 * s),
            f"shoulder.{other}.flex": 60 + 30 * s,
        }
        p |= {f"shoulder.{x}.abd": -30.0 for x in SIDES}
        p |= {f"elbow.{x}.flex": 90 + 20 * s for x in SIDES}
    elif family == "lean_back":  # a back bend, the arms thrown back
        p = {"spine.flex": -(20 + 5 * s), "neck.flex": -(30 + 10 * s), "pelvis.tilt": -15 * s}
        for x in SIDES:
            p |= {
                f"hip.{x}.flex": -(10 + 10 * s),
                f"knee.{x}.flex": 15 + 20 * s,
                f"shoulder.{x}.flex": -(25 + 15 * s),
                f"shoulder.{x}.abd": rng.uniform(-20, 60),
            }
    else:
        known = ", ".join(dict.fromkeys(HARD_FAMILIES + VALIDATION_FAMILIES))
        raise ValueError(f"unknown hard pose family {family!r}; known: {known}")
    jitter = {k: rng.normal(0.0, 4.0) for k in DOFS}
    return clip_to_limits({k: p.get(k, 0.0) + jitter[k] for k in DOFS})
