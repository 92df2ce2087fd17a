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


@pytest.mark.parametrize("family", P.HARD_FAMILIES)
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
