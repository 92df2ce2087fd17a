import numpy as np
import pytest

from nit_addon.lab import poses as P


def _poses(sampler, family, seed=0):
    """Five poses of a family, each checked to hold every DOF within its limits."""
    rng = np.random.default_rng(seed)
    for _ in range(5):
        pose = sampler(family, rng)
        assert set(pose) == set(P.DOFS)
        for k, v in pose.items():
            lo, hi = P.LIMITS[k]
            assert lo <= v <= hi, (k, v)
        yield pose


@pytest.mark.parametrize("family", P.FAMILIES)
def test_family_poses_stay_within_joint_limits(family):
    for pose in _poses(P.family_pose, family):
        assert max(abs(v) for v in pose.values()) > 15  # a family is a real pose, not jitter


def test_random_poses_are_seeded_and_bounded():
    a = [P.random_pose(np.random.default_rng(3)) for _ in range(2)]
    assert a[0] == a[1]
    assert a[0] != P.random_pose(np.random.default_rng(4))


def test_unknown_family_is_named():
    with pytest.raises(ValueError, match="unknown pose family 'moonwalk'"):
        P.family_pose("moonwalk", np.random.default_rng(0))


def test_joint_angles_bend_the_anny_skeleton_the_anatomical_way():
    """Knee flexion moves the ankle back (+Y), hip flexion the knee forward (-Y), left abduction the
    left knee outward (+X), shoulder abduction the elbow up, elbow flexion the hand towards the
    shoulder: checked on anny's own joints."""
    anny = pytest.importorskip("anny")
    import torch

    m = anny.Anny().to(torch.float32)
    labels = list(m.bone_labels)

    def joint(pose, bone):
        mats = P.pose_matrices([pose], labels, m.reference_bone_orientations.numpy())
        with torch.no_grad():
            return m(pose_parameters=mats)["bone_poses"][0, labels.index(bone), :3, 3].numpy()

    rest = dict.fromkeys(P.DOFS, 0.0)
    d = joint(rest | {"knee.L.flex": 60}, "foot.L") - joint(rest, "foot.L")
    assert d[1] > 0.1
    d = joint(rest | {"hip.R.flex": 60}, "lowerleg01.R") - joint(rest, "lowerleg01.R")
    assert d[1] < -0.1
    d = joint(rest | {"hip.L.abd": 30}, "lowerleg01.L") - joint(rest, "lowerleg01.L")
    assert d[0] > 0.1
    for side in "LR":
        d = joint(rest | {f"shoulder.{side}.abd": 90}, f"lowerarm01.{side}") - joint(
            rest, f"lowerarm01.{side}"
        )
        assert d[2] > 0.2
    bent = joint(rest | {"elbow.L.flex": 90}, "wrist.L")
    shoulder = joint(rest, "upperarm01.L")
    assert np.linalg.norm(bent - shoulder) < np.linalg.norm(joint(rest, "wrist.L") - shoulder) - 0.1
    assert bent[1] < joint(rest, "wrist.L")[1]  # the hand comes forward, not backward


@pytest.mark.parametrize("family", dict.fromkeys(P.HARD_FAMILIES + P.VALIDATION_FAMILIES))
def test_hard_poses_reach_the_joint_limits_and_stay_within_them(family):
    for pose in _poses(P.hard_pose, family, seed=1):
        # some joint within a fifth of its range from a limit: at an edge, not a mild pose
        near = [
            min(v - P.LIMITS[k][0], P.LIMITS[k][1] - v) / np.ptp(P.LIMITS[k])
            for k, v in pose.items()
        ]
        assert min(n for n, k in zip(near, pose, strict=True) if abs(pose[k]) > 15) < 0.2


def test_unknown_hard_family_is_named():
    with pytest.raises(ValueError, match="unknown hard pose family 'moonwalk'"):
        P.hard_pose("moonwalk", np.random.default_rng(0))


def test_euler_angles_follow_blenders_xyz_order():
    """MPFB's poses are Blender XYZ Euler angles: X applied first, then Y, then Z (as scipy's
    extrinsic "xyz")."""
    from scipy.spatial.transform import Rotation

    a = (0.3, -0.7, 1.1)
    assert np.allclose(P.euler_xyz(a), Rotation.from_euler("xyz", a).as_matrix())


def test_validation_poses_look_like_their_names_on_anny():
    """On the average anny body: arms folded crosses each hand past the midline with the forearms
    level in front of the chest, and neither it nor MPFB's T-poses go through the body; each
    T-pose (default, game-engine and CMU rigs) holds the hands out level with the shoulders."""
    pytest.importorskip("anny")
    from nit_addon.lab.mpfb_poses import RIGS, library_poses
    from nit_addon.lab.synth import BodyModel, CollisionCheck, Identity

    body = BodyModel()
    check = CollisionCheck(body.template)
    part = np.array(body.template.part_names)[body.template.part_labels]
    rng = np.random.default_rng(0)
    folded = [P.hard_pose("arms_folded", rng) for _ in range(3)]
    tposes = [p for _, p in library_poses(list(body.model.bone_labels))]
    assert len(tposes) == len(RIGS)
    v = body.generate([Identity({}, {})] * 6, folded + tposes)
    assert check.depth(v).max() < 0.015
    hand = {s: v[:, part == f"hand.{s}"].mean(axis=1) for s in "LR"}  # (6, 3) each
    upper = {s: v[:, part == f"upperarm.{s}"].mean(axis=1) for s in "LR"}
    chest = v[:, part == "chest"].mean(axis=1)
    f = slice(0, 3)
    assert (hand["L"][f, 0] < 0).all() and (hand["R"][f, 0] > 0).all()  # past the midline
    assert (np.abs(hand["L"][f, 2] - chest[f, 2]) < 0.12).all()  # at the chest's height
    assert (hand["L"][f, 1] < chest[f, 1] - 0.1).all()  # in front of it (the body faces -Y)
    t = slice(3, 6)
    for s, out in (("L", 1), ("R", -1)):
        assert (out * hand[s][t, 0] > 0.6).all()  # the arms spread: hands 0.6 m out or more
        assert (np.abs(hand[s][t, 2] - upper[s][t, 2]) < 0.06).all()  # level with the upper arm


def test_the_shoulder_girdle_moves_only_where_asked_and_lifts_with_the_arm():
    """A pose without girdle keys leaves the clavicles and shoulder blades at rest (the sets drawn
    before them are unchanged); with_girdle raises them more as the arm rises, within limits, and
    its elevation lifts the shoulder joint (checked on anny's joints)."""
    anny = pytest.importorskip("anny")
    import torch

    m = anny.Anny().to(torch.float32)
    labels = list(m.bone_labels)
    ref = m.reference_bone_orientations.numpy()
    rest = dict.fromkeys(P.DOFS, 0.0)
    girdle = [labels.index(f"{b}.{s}") for b, _ in P.GIRDLE_SHARE for s in P.SIDES]
    plain = P.pose_matrices([rest | {"shoulder.L.abd": 120.0}], labels, ref)[0]
    assert torch.equal(plain[girdle], torch.eye(4).expand(len(girdle), 4, 4))
    rng = np.random.default_rng(0)
    low = [P.with_girdle(rest, rng)["girdle.L.elev"] for _ in range(200)]
    high = [
        P.with_girdle(rest | {"shoulder.L.abd": 130.0}, rng)["girdle.L.elev"] for _ in range(200)
    ]
    assert np.mean(high) > np.mean(low) + 20
    for pose in (P.with_girdle(P.random_pose(rng), rng) for _ in range(50)):
        for k in P.GIRDLE_DOFS:
            assert P.GIRDLE_LIMITS[k][0] <= pose[k] <= P.GIRDLE_LIMITS[k][1]

    def shoulder(pose, s):
        mats = P.pose_matrices([pose], labels, ref)
        with torch.no_grad():
            return m(pose_parameters=mats)["bone_poses"][0, labels.index(f"upperarm01.{s}"), :3, 3]

    lifted = rest | {k: 0.0 for k in P.GIRDLE_DOFS} | {"girdle.L.elev": 20.0, "girdle.R.elev": 20.0}
    for s in P.SIDES:
        assert float(shoulder(lifted, s)[2] - shoulder(rest, s)[2]) > 0.02


def test_free_turns_turn_only_their_bones_and_only_where_asked():
    """A pose without free-turn keys poses every bone as before (the sets drawn before them are
    unchanged); with_free_turns turns only FREE_BONES, within FREE_LIMITS, and a foot's yaw turns
    it about the vertical (anny's posed foot, checked)."""
    anny = pytest.importorskip("anny")
    import torch

    m = anny.Anny().to(torch.float32)
    labels = list(m.bone_labels)
    ref = m.reference_bone_orientations.numpy()
    rng = np.random.default_rng(0)
    pose = P.random_pose(rng)
    assert not set(P.FREE_DOFS) & set(pose)
    free = P.with_free_turns(pose, rng)
    for k in P.FREE_DOFS:
        assert P.FREE_LIMITS[k][0] <= free[k] <= P.FREE_LIMITS[k][1]
    assert sum(abs(free[k]) > 0 for k in P.FREE_DOFS) >= 4
    plain, turned = P.pose_matrices([pose, free], labels, ref)
    moved = {labels[b] for b in range(len(labels)) if not torch.allclose(plain[b], turned[b])}
    assert moved == {P.FREE_BONES[k][0] for k in P.FREE_DOFS if free[k] != 0.0}

    def foot(pose):
        with torch.no_grad():
            r = m(pose_parameters=P.pose_matrices([pose], labels, ref))["bone_poses"][0]
        return r[labels.index("foot.L"), :3, :3].numpy().astype(np.float64)

    rest = dict.fromkeys(P.DOFS, 0.0)
    yawed = rest | dict.fromkeys(P.FREE_DOFS, 0.0) | {"ankle.L.yaw": 30.0}
    turn = foot(yawed) @ foot(rest).T
    assert np.allclose(turn[:, 2], [0, 0, 1], atol=1e-5)  # about the vertical
    assert np.isclose(np.degrees(np.arctan2(turn[1, 0], turn[0, 0])), 30.0, atol=1e-3)
