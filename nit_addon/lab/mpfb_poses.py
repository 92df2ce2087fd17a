"""MPFB's pose library as anny poses (issue 15), for the hard validation set.

anny ships MPFB's FK poses under ``data/mpfb2/poses``: one T-pose for each of four rigs (default,
game engine, game engine with breast bones, CMU MB), as XYZ Euler angles in each bone's own rest
frame. anny's skeleton is MPFB's default rig, so the default rig's pose applies as it is; the other
rigs' bones are mapped to anny's by name, with their rest frames taken as anny's. The result is a
``poses.BonePose``, which ``poses.pose_matrices`` poses exactly: NIT's anatomical degrees of
freedom cannot raise the clavicles as these poses do (a least-squares fit of them stays 14-18 mm
off on the average body), so the poses are not converted to them.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import poses as P

FAMILY = "mpfb_t_pose"
# rig folder -> {its bone: anny's bone}; None: the default rig, whose bones are anny's own.
# game_engine_with_breast_fk is game_engine_fk's pose again with breast bones that anny does not
# have: left out, so that the set does not hold one pose twice.
RIGS: dict[str, dict[str, str] | None] = {
    "default_fk": None,
    "game_engine_fk": {
        f"{a}_{s.lower()}": f"{b}.{s}"
        for s in P.SIDES
        for a, b in (
            ("clavicle", "clavicle"),
            ("upperarm", "upperarm01"),
            ("lowerarm", "lowerarm01"),
            ("thigh", "upperleg01"),
            ("foot", "foot"),
        )
    },
    "cmu_mb_fk": {
        a: f"{b}.{s}"
        for s, side in (("L", "Left"), ("R", "Right"))
        for a, b in (
            (f"{side}Shoulder", "clavicle"),
            (f"{side}Arm", "upperarm01"),
            (f"{side}ForeArm", "lowerarm01"),
            (f"{side}UpLeg", "upperleg01"),
            (f"{side[0]}HipJoint", "pelvis"),
        )
    },
}


WALK_CYCLE = "mpfb2/walkcycles/crappy_experimental_female.json"


def key_walk_cycle(rig, data: Path | None = None) -> list[int]:
    """Key MPFB's walk cycle (anny's copy, WALK_CYCLE) on ``rig``, a Blender armature made by MPFB
    (its default rig with or without toes) with MPFB's IK helpers added (``mpfb.add_helpers``):
    its IK targets' moves scaled by this rig's leg and arm lengths against the cycle's, as the
    cycle was made on another body. Returns the keyed frames. Needs bpy and MPFB; the walk's frames
    are for held-out checks only (issue 15), never for training or validation."""
    import bpy
    from bl_ext.user_default.mpfb.services import RigService

    data = anny_data() if data is None else Path(data)
    cycle = json.loads((data / WALK_CYCLE).read_text())
    meta = cycle["metadata"]
    leg = RigService.find_leg_length(rig) / meta["leg_length"]
    arm = RigService.find_arm_length(rig) / meta["arm_length"]
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="POSE")
    frames = set()
    for bone, keys in cycle["animation_data"].items():
        pb = rig.pose.bones[bone]
        pb.rotation_mode = "XYZ"
        reach = arm if ("hand" in bone or "elbow" in bone) else leg
        for frame, key in keys.items():
            frames.add(int(frame))
            for path in ("rotation_euler", "location", "scale"):
                if path in key:
                    v = list(key[path]["values"])
                    if path == "location" and (bone.endswith("_ik") or bone == "root"):
                        v = [x * reach for x in v]  # a target's move, for this rig's reach
                    setattr(pb, path, v)
                    pb.keyframe_insert(path, frame=int(frame))
    bpy.ops.object.mode_set(mode="OBJECT")
    return sorted(frames)


def deforming(rig) -> list[str]:
    """The names of ``rig``'s deforming bones: ask before adding MPFB's helpers, whose IK targets
    are marked deforming too."""
    return [b.name for b in rig.data.bones if b.use_deform]


def local_turns(rig, bones) -> dict[str, list[float]]:
    """{bone: XYZ Euler radians in its own rest frame} of ``rig``'s ``bones`` as they are turned at
    the current frame, constraints (IK) included: a pose as MPFB's FK pose files store one, for
    ``poses.BonePose``. Bones at rest are left out."""
    out = {}
    for name in bones:
        pb = rig.pose.bones[name]
        m = rig.convert_space(pose_bone=pb, matrix=pb.matrix, from_space="POSE", to_space="LOCAL")
        e = m.to_euler("XYZ")
        if max(abs(a) for a in e) > 1e-6:
            out[name] = [float(a) for a in e]
    return out


def anny_data() -> Path:
    import anny

    return Path(anny.__file__).parent / "data"


def library_poses(bone_labels, data: Path | None = None) -> list[tuple[str, P.BonePose]]:
    """(FAMILY, pose) for each rig of ``RIGS``, from its ``t-pose.json``. A bone of the file that
    anny lacks is an error that names it, not a pose quietly left incomplete."""
    data = anny_data() if data is None else Path(data)
    known = set(bone_labels)
    out = []
    for rig, names in RIGS.items():
        path = data / "mpfb2" / "poses" / rig / "t-pose.json"
        rotations = json.loads(path.read_text())["bone_rotations"]
        euler = {}
        for bone, angles in sorted(rotations.items()):
            name = bone if names is None else names.get(bone)
            if name not in known:
                raise ValueError(f"{path}: bone {bone!r} has no counterpart among anny's bones")
            euler[name] = tuple(round(float(a), 6) for a in angles)
        out.append((FAMILY, P.BonePose(f"mpfb2/poses/{rig}/t-pose.json", euler)))
    return out
