"""Registration of characters on other meshes (issue 14), with exact ground truth from anny's own
retopology (``notoes``, 12,272 vertices): anny builds the same identity and pose on it and on the
template, so the template's true place on the foreign mesh is known.

    python benchmarks/registration.py correspondence [N_IDENTITIES=2]
        register posed foreign bodies (moved and turned in the scene): the template read back
        against its true place (mean / p95 mm), the rig's body residual, seconds
    python benchmarks/registration.py transfer [N_TRIPLETS=12]
        the same triplets (identity at rest, a pose) with the identity, the pose source or both on
        the foreign mesh against both on the template (centred error against the truth, mm), and
        the per-frame cost of a foreign pose sequence beyond the template path

Figures go to stdout; the README quotes them with the machine they ran on.
"""

from __future__ import annotations

import sys
import time

import numpy as np

FOREIGN = "notoes"
FAMILIES = ("rest", "t_pose", "walk", "run", "sit", "squat", "kneel", "arms_overhead")
FAMILIES += ("arms_crossed", "kick", "bend", "twist", "lunge", "reach")


def placed(v, turn_deg: float, shift) -> np.ndarray:
    t = np.deg2rad(turn_deg)
    r = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])
    return np.asarray(v, np.float64) @ r.T + np.asarray(shift, np.float64)


def pose_of(family: str, rng) -> dict:
    from nit_addon.lab import poses as P

    if family == "rest":
        return {}
    if family == "t_pose":
        return {"shoulder.L.abd": 45.0, "shoulder.R.abd": 45.0}
    return P.family_pose(family, rng, strength=1.0)


class Pairs:
    """The same identities and poses on the template and on the foreign mesh."""

    def __init__(self):
        from nit_addon.lab.synth import BodyModel

        self.template = BodyModel()
        self.foreign = BodyModel(FOREIGN)

    def make(self, ids, poses):
        return self.template.generate(ids, poses), self.foreign.generate(ids, poses)


def identities(pairs: Pairs, n: int, seed: int):
    from nit_addon.lab.synth import sample_identity

    rng = np.random.default_rng(seed)
    return [sample_identity(rng, pairs.template.lc_labels, extreme_rate=0.0) for _ in range(n)]


def correspondence(n_ids: int) -> None:
    import nit_addon as nit

    pairs = Pairs()
    rng = np.random.default_rng(11)
    ids = identities(pairs, n_ids, 5)
    print(f"foreign mesh: anny {FOREIGN!r}, {pairs.foreign.n_vertices} vertices; moved and turned")
    print("pose            read-back mean / p95 mm   body residual mm   seconds   outcome")
    rows = []
    for family in FAMILIES:
        for k, ident in enumerate(ids):
            tmpl, fgn = pairs.make([ident], [pose_of(family, rng)])
            turn, shift = 40.0 + 77.0 * k, (1.5 * k - 1.0, 0.7, 0.0)
            truth, mesh = placed(tmpl[0], turn, shift), placed(fgn[0], turn, shift)
            t0 = time.perf_counter()
            try:
                reg = nit.register(mesh, pairs.foreign.faces)
            except nit.RegistrationError as e:
                print(f"{family:15s} refused ({time.perf_counter() - t0:.1f} s): {e}")
                rows.append((family, np.nan, np.nan))
                continue
            err = 1000 * np.linalg.norm(reg.read(mesh) - truth, axis=1)
            rows.append((family, err.mean(), np.percentile(err, 95)))
            print(
                f"{family:15s} {err.mean():8.1f} / {np.percentile(err, 95):6.1f}"
                f"          {reg.body_residual_mm:8.1f}        {reg.seconds:6.1f}",
                flush=True,
            )
    done = np.array([r[1] for r in rows])
    ok = done[np.isfinite(done)]
    print(
        f"registered {len(ok)}/{len(done)}; read-back mean over them {ok.mean():.1f} mm, "
        f"median {np.median(ok):.1f} mm, under 20 mm: {(ok < 20).sum()}"
    )


def main() -> None:
    what = sys.argv[1] if len(sys.argv) > 1 else "correspondence"
    n = int(sys.argv[2]) if len(sys.argv) > 2 else None
    if what == "correspondence":
        correspondence(n or 2)
    else:
        raise SystemExit(f"unknown benchmark {what!r}: correspondence or transfer")


if __name__ == "__main__":
    main()
