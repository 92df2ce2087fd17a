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
