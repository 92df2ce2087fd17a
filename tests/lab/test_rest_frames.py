"""anny's own rest from a body in its reference pose (``skinning.rest_frames``, ``anny_rest``)
and the rig route from there (``skinning.rest_route``), against anny itself."""

import numpy as np
import pytest

from nit_addon import skinning
from nit_addon.geometry import mean_vertex_error_mm, per_vertex_error_mm
from nit_addon.prior import polar_rotation

pytest.importorskip("anny")


@pytest.fixture(scope="module")
def bodies():
    """Three regular identities, an extreme and a wide one, held out of the regressor's fit (its
    seeds are 0 and 1), at rest and in three hard poses: a deep squat, a stride, arms overhead."""
    from nit_addon.lab.build_rig import frames_identities, reference_bodies
    from nit_addon.lab.poses import hard_pose
    from nit_addon.lab.synth import BodyModel

    bm = BodyModel()
    ids = frames_identities(bm, 3, 1, 1, seed=7)
    ref, _, cov, rest = reference_bodies(bm, ids)
    poses = [hard_pose(f, np.random.default_rng(3)) for f in ("deep_squat", "stride", "overhead")]
    posed = [bm.generate(ids, [p] * len(ids)).astype(np.float64) for p in poses]
    return ref, polar_rotation(cov), rest, posed


def _turn_deg(a, b):
    """Each bone's turn from its parent's, a against b (degrees)."""
    rel_a = a[1:] @ np.swapaxes(a[:-1], -1, -2)
    rel_b = b[1:] @ np.swapaxes(b[:-1], -1, -2)
    c = (np.trace(np.swapaxes(rel_a, -1, -2) @ rel_b, axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def test_rest_orientations_are_read_from_the_reference_pose(bodies):
    """Each bone's rest orientation read from the body's vertices: its turn from its parent within
    a degree on average for regular identities, within 2.5 for the extreme and wide ones (the
    build measured 0.51 and 1.75); the raw turns are several times that."""
    ref, frames, _, _ = bodies
    got = [_turn_deg(skinning.rest_frames(b), f).mean() for b, f in zip(ref, frames, strict=True)]
    assert max(got[:3]) < 1.0 and max(got[3:]) < 2.5, got
    raw = [_turn_deg(np.broadcast_to(np.eye(3), f.shape), f).mean() for f in frames]
    assert min(raw) > 3 * max(got), raw


def test_the_reference_pose_is_undone_to_annys_rest(bodies):
    """A body in the reference pose taken back to anny's rest: nearer to anny's rest body than the
    reference body is (about 6 mm away), and skinned into the reference pose again it is the body
    it was taken from (its heads read again from the rest found: under 0.2 mm on average)."""
    ref, _, rest, _ = bodies
    for r, want in zip(ref, rest, strict=True):
        got = skinning.anny_rest(r)
        apart = per_vertex_error_mm(got.body, want, align=False).mean()
        assert apart < 0.5 * per_vertex_error_mm(r, want, align=False).mean()
        turn = skinning.reference_turns(got.frames)
        again = skinning.skinned(got.body, skinning.Turns(turn, got.heads[0], 0.0), got.heads)
        off = np.linalg.norm(again - r, axis=1)
        assert off.mean() < 2e-4 and off.max() < 5e-4, (off.mean(), off.max())


def test_the_rest_route_poses_an_identity_as_anny_does(bodies):
    """The first identity's poses put on the others from anny's rest: nearer anny's own bodies in
    those poses (aligned) than the same fit from the bodies as given in the reference pose, whose
    skinning does not compose with anny's: measured 4.0 against 5.4 mm on average. (With anny's
    true rest, orientations and heads it is 0.1-0.6 mm; the joints read from the vertices, about
    1 mm off, are most of the rest.)"""
    ref, _, _, posed = bodies
    rests = [skinning.anny_rest(r) for r in ref]
    got, before = [], []
    for p in posed:
        turns = skinning.bone_turns(p[0], ref[0])
        for k in range(1, len(ref)):
            got.append(mean_vertex_error_mm(skinning.rest_route(p[0], rests[0], rests[k])[0], p[k]))
            before.append(mean_vertex_error_mm(skinning.skinned(ref[k], turns), p[k]))
    assert np.mean(got) < 5.0 and np.mean(got) < 0.85 * np.mean(before), (got, before)
