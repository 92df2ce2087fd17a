"""Helpers of the core's tests."""

import numpy as np


def random_rigid(rng, translate=1.0):
    """(3, 3) proper rotation as applied to row vectors, and a (3,) translation."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q, rng.normal(size=3) * translate


def crouch(rig):
    """The rig's bones' turns of a crouch: hips and knees bent far, arms reaching forward."""
    import torch

    rot = torch.zeros(len(rig.bones), 3)
    for side, out in (("L", 1.0), ("R", -1.0)):
        rot[rig.bone(f"upperleg01.{side}")] = torch.tensor([-1.7, 0.0, 0.0])
        rot[rig.bone(f"lowerleg01.{side}")] = torch.tensor([2.0, 0.0, 0.0])
        rot[rig.bone(f"upperarm01.{side}")] = torch.tensor([-1.3, -out * 0.7, 0.0])
    return rot


def crouching_body() -> np.ndarray:
    """The rig's mean body crouched, posed by the rig's own skinning: a template body far from
    any start of the fit."""
    import torch

    from nit_addon.fitting import load_rig

    rig = load_rig()
    zero = torch.zeros(rig.n_components)
    with torch.no_grad():
        x = rig.pose(zero, crouch(rig), torch.zeros(3), torch.tensor(0.0))
    return x.numpy().astype(np.float64)


def posed_bruno(samples) -> np.ndarray:
    """(13718, 3) float64: Bruno at rest skinned into Ada's walk (frame 12) by the rig's turns
    fitted on Ada: a posed identity whose rest body is known."""
    from nit_addon import skinning

    walk = np.asarray(samples["walk"][12], dtype=np.float64)
    turns = skinning.bone_turns(walk, np.asarray(samples["rest"]["Ada"], dtype=np.float64))
    return skinning.skinned(np.asarray(samples["rest"]["Bruno"], dtype=np.float64), turns)
