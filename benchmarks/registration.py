"""Registration of characters on other meshes (issue 14), with exact ground truth from anny's own
retopology (``notoes``, 12,272 vertices): anny builds the same identity and pose on it and on the
template, so the template's true place on the foreign mesh is known.

    python benchmarks/registration.py correspondence [N_IDENTITIES=2 [FAMILY,FAMILY...]]
        register posed foreign bodies (moved and turned in the scene): the template read back
        against its true place (mean / p95 mm), the rig's body residual, seconds
    python benchmarks/registration.py transfer [N_TRIPLETS=12]
        the same triplets (identity at rest, a pose) with the identity, the pose source or both on
        the foreign mesh against both on the template (centred error against the truth, mm), and
        the per-frame cost of a foreign pose sequence beyond the template path
    python benchmarks/registration.py through [N_TRIPLETS=12]
        those pose sources read through a registration made on a posed body (a deep squat,
        sitting) against through one at rest, as a session whose first mesh was posed
    python benchmarks/registration.py frames
        that per-frame cost alone
    python benchmarks/registration.py dressed
        a dressed identity (ExtAnny's dressed set) on remeshes of our own making

    python benchmarks/registration.py picture [OUT=docs/foreign_topology.png]
        one triplet with both characters on the foreign mesh, coloured by error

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


def correspondence(n_ids: int, families=FAMILIES) -> None:
    import nit_addon as nit

    pairs = Pairs()
    rng = np.random.default_rng(11)
    ids = identities(pairs, n_ids, 5)
    print(f"foreign mesh: anny {FOREIGN!r}, {pairs.foreign.n_vertices} vertices; moved and turned")
    print("pose            read-back mean / p95 mm   body residual mm   seconds   outcome")
    rows = []
    draws = {f: [pose_of(f, rng) for _ in ids] for f in FAMILIES}  # the same whichever are run
    for family in families:
        for k, ident in enumerate(ids):
            tmpl, fgn = pairs.make([ident], [draws[family][k]])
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


def centred_mm(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(1000 * np.linalg.norm(a - a.mean(0) - b + b.mean(0), axis=1).mean())


class Triplet:
    """One case of ``triplets``: an identity at rest (template and foreign, and in T-pose on the
    foreign mesh), its truth in the pose, and a pose source of another identity, moved and
    turned."""

    def __init__(self, pairs: Pairs, n: int, rng):
        from nit_addon.lab import poses as P
        from nit_addon.lab.synth import sample_identity

        labels = pairs.template.lc_labels
        self.n = n
        self.ident = sample_identity(rng, labels, extreme_rate=0.25)
        self.family = P.FAMILIES[n % len(P.FAMILIES)]
        pose = P.family_pose(self.family, rng)
        self.src_id = sample_identity(rng, labels, extreme_rate=0.0)
        t_pose = {"shoulder.L.abd": 45.0, "shoulder.R.abd": 45.0}
        tm, fg = pairs.make([self.ident] * 2 + [self.src_id, self.ident], [{}, pose, pose, t_pose])
        turn, shift = 60.0 * n, (0.5 * n, -0.3 * n, 0.0)
        self.id_t, self.id_f, self.t_posed_f = tm[0], fg[0], fg[3]
        self.truth_t, self.truth_f = placed(tm[1], turn, shift), placed(fg[1], turn, shift)
        self.src_t, self.src_f = placed(tm[2], turn, shift), placed(fg[2], turn, shift)


def triplets(pairs: Pairs, n: int):
    """The same n triplets for every benchmark that reads them (one random stream)."""
    rng = np.random.default_rng(23)
    for k in range(n):
        yield Triplet(pairs, k, rng)


def transfer(n_triplets: int) -> None:
    """Each triplet: an identity at rest, a pose; every case scored against its own exact truth
    (on the template or on the foreign mesh), with transfer()'s defaults."""
    import nit_addon as nit

    pairs = Pairs()
    faces = pairs.foreign.faces
    cases = ("template", "identity", "pose", "pose*", "both", "T-posed identity")
    print(
        f"foreign mesh: anny {FOREIGN!r} ({pairs.foreign.n_vertices} vertices); pose sources "
        "turned and moved; pose* = the pose source registered on itself (its own posed mesh, "
        "as the first frame of a mesh cache is), the others read through the identity's "
        "registration at rest (the first character's); centred error against the truth, mm"
    )
    print("triplet  family          " + "  ".join(f"{c:>9s}" for c in cases))
    rows = []
    for t in triplets(pairs, n_triplets):
        # the first character registered at rest serves every later one on its mesh (the
        # correspondence is the topology's), as in a session
        reg_rest = nit.registration_for(t.id_f, faces)
        reg_posed = nit.register(t.src_f, faces)
        err = {
            "template": centred_mm(nit.transfer(t.src_t, t.id_t), t.truth_t),
            "identity": centred_mm(
                nit.transfer(t.src_t, t.id_f, identity_faces=reg_rest), t.truth_f
            ),
            "pose": centred_mm(nit.transfer(t.src_f, t.id_t, pose_faces=reg_rest), t.truth_t),
            "pose*": centred_mm(nit.transfer(t.src_f, t.id_t, pose_faces=reg_posed), t.truth_t),
            "both": centred_mm(
                nit.transfer(t.src_f, t.id_f, pose_faces=reg_rest, identity_faces=reg_rest),
                t.truth_f,
            ),
            "T-posed identity": centred_mm(
                nit.transfer(t.src_t, t.t_posed_f, identity_faces=reg_rest), t.truth_f
            ),
        }
        rows.append([err[c] for c in cases])
        line = "  ".join(f"{err[c]:9.1f}" for c in cases)
        print(f"{t.n:7d}  {t.family:14s}  {line}   ({t.ident.kind})", flush=True)
    m = np.asarray(rows).mean(0)
    print("mean                    " + "  ".join(f"{v:9.1f}" for v in m))
    base = m[0]
    bound = max(1.25 * base, base + 3.0)
    print(
        f"bound 1.25x template or +3 mm: {bound:.1f} mm; identity, pose, both within it: "
        + ", ".join(
            f"{c} {'yes' if v <= bound else 'NO'}" for c, v in zip(cases[1:5], m[1:5], strict=True)
        )
    )
    frame_cost(pairs, faces, t.src_id, t.id_t)  # the last triplet's


def through(n_triplets: int, posed=(2, 3)) -> None:
    """A session whose first mesh of a topology is posed: every triplet's pose source read
    through the registration made on triplet k's posed source (a deep squat, sitting) against
    through the first identity's at rest (``api.registration_for`` now registers the topology
    again on the first standing body it sees). Centred error against the truth, mm."""
    import nit_addon as nit

    pairs = Pairs()
    faces = pairs.foreign.faces
    cases = list(triplets(pairs, max(n_triplets, max(posed) + 1)))
    regs = {f"{cases[k].family} (posed)": nit.register(cases[k].src_f, faces) for k in posed}
    regs["rest"] = nit.register(cases[0].id_f, faces)
    print("registration made on:  " + "  ".join(f"{k:>16s}" for k in regs))
    rows = []
    for c in cases[:n_triplets]:
        row = [
            centred_mm(nit.transfer(c.src_f, c.id_t, pose_faces=r), c.truth_t)
            for r in regs.values()
        ]
        rows.append(row)
        print(f"{c.n:3d} {c.family:18s} " + "  ".join(f"{x:16.1f}" for x in row), flush=True)
    print("mean                   " + "  ".join(f"{x:16.1f}" for x in np.mean(rows, 0)))


def frame_cost(pairs, faces, src_id, id_t, n_frames: int = 32, repeats: int = 5) -> None:
    """The per-frame cost of a foreign pose sequence (a walk) beyond the same on the template:
    feed-forward frames (no fine-tune, whose one-off seconds would drown the difference), the
    median of ``repeats`` runs after one that warms the caches."""
    import nit_addon as nit
    from nit_addon.lab import poses as P

    rng = np.random.default_rng(5)
    clip = [P.family_pose("walk", rng, strength=0.8, phase=k / n_frames) for k in range(n_frames)]
    frames_t, frames_f = pairs.make([src_id] * n_frames, clip)
    reg = nit.registration_for(frames_f[0], faces)
    times = []
    for _ in range(repeats + 1):
        row = []
        for frames, options in ((frames_t, {}), (frames_f, {"pose_faces": reg})):
            t0 = time.perf_counter()
            nit.transfer_sequence(frames, id_t, finetune="none", **options)
            row.append(1000 * (time.perf_counter() - t0) / n_frames)
        times.append(row)
    t_template, t_foreign = np.median(times[1:], axis=0)
    print(
        f"walk of {n_frames} frames, feed-forward: template {t_template:.1f} ms a frame, "
        f"foreign pose source {t_foreign:.1f} ms a frame (+{t_foreign - t_template:.1f} ms; median "
        f"of {repeats})"
    )


def dressed(dataset: str = "data/extanny", n: int = 8) -> None:
    """A dressed identity (ExtAnny's dressed set: a garment layer over the body) on meshes of our
    own making (``lab.remesh``: the coarse 2,297-vertex level and the 55k subdivided mesh, both
    shuffled; exact truth through the same map), against the same triplets on the template:
    ``transfer()``'s defaults, mean per-vertex error after alignment."""
    import nit_addon as nit
    from nit_addon.geometry import mean_vertex_error_mm
    from nit_addon.lab import remesh
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.evaluate import triplets

    seen, cases = set(), []
    for c in triplets(load_dataset(dataset), "dressed", 200):  # one per identity and family
        if (c.identity_key, c.family) not in seen:
            seen.add((c.identity_key, c.family))
            cases.append(c)
    cases = cases[:n]

    def err(out, truth) -> float:
        return float(mean_vertex_error_mm(out, np.asarray(truth)).mean())

    for name, mesh in (("coarse", remesh.coarse()), ("subdivided", remesh.subdivided())):
        regs, rows = {}, []
        for c in cases:
            if c.identity_key not in regs:
                regs[c.identity_key] = nit.register(mesh.apply(c.identity), mesh.faces)
                r = regs[c.identity_key]
                print(f"  {name}: {c.identity_key} registered in {r.seconds:.0f} s", flush=True)
            out = nit.transfer(
                c.source, mesh.apply(c.identity), identity_faces=regs[c.identity_key]
            )
            rows.append(
                (err(nit.transfer(c.source, c.identity), c.truth), err(out, mesh.apply(c.truth)))
            )
            print(
                f"{name:10s} {c.family:12s} template {rows[-1][0]:5.1f}  "
                f"foreign {rows[-1][1]:5.1f} mm"
            )
        m = np.mean(rows, axis=0)
        print(
            f"{name}: mean of {len(rows)} template {m[0]:.1f}, dressed identity on it {m[1]:.1f} mm"
        )


def picture(out: str) -> None:
    """A sitting pose source and an identity at rest, both on the foreign mesh, each coloured by
    its error against the truth: the result through the character's registration at rest, the
    same triplet on the template, and the pose source registered on itself (sitting): its
    read-back and the result through it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import nit_addon as nit
    from nit_addon.lab.render import error_colors, fit_extent, render
    from nit_addon.lab.synth import sample_identity

    pairs = Pairs()
    rng = np.random.default_rng(7)
    labels = pairs.template.lc_labels
    ident = sample_identity(rng, labels, extreme_rate=0.0)
    src_id = sample_identity(rng, labels, extreme_rate=0.0)
    pose = pose_of("sit", rng)
    tm, fg = pairs.make([ident, ident, src_id], [{}, pose, pose])
    faces_f, faces_t = pairs.foreign.faces, nit.load_template().faces
    at_rest = nit.register(fg[0], faces_f)  # the character, standing
    sitting = nit.register(fg[2], faces_f)  # the pose source registered on itself
    read = sitting.read(fg[2])

    def err(a, b):
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        return 1000 * np.linalg.norm(a - a.mean(0) - b + b.mean(0), axis=1)

    both = nit.transfer(fg[2], fg[0], pose_faces=at_rest, identity_faces=at_rest)
    both_s = nit.transfer(fg[2], fg[0], pose_faces=sitting, identity_faces=at_rest)
    on_t = nit.transfer(tm[2], tm[0])
    e_read, e_both, e_s, e_t = (
        err(read, tm[2]),
        err(both, fg[1]),
        err(both_s, fg[1]),
        err(on_t, tm[1]),
    )
    n = pairs.foreign.n_vertices
    panels = [
        (fg[0], faces_f, None, f"identity, its own mesh\n({n:,} vertices)"),
        (fg[2], faces_f, None, "pose source: another\ncharacter on that mesh"),
        (both, faces_f, e_both, f"result (registered\nstanding): {e_both.mean():.1f} mm"),
        (on_t, faces_t, e_t, f"same triplet, template\nmeshes: {e_t.mean():.1f} mm"),
        (read, faces_t, e_read, f"source registered\nsitting: {e_read.mean():.1f} mm off"),
        (both_s, faces_f, e_s, f"result through that\nregistration: {e_s.mean():.1f} mm"),
    ]
    ext = fit_extent(np.concatenate([np.asarray(p[0], np.float64) for p in panels]), "front")
    fig, axes = plt.subplots(1, len(panels), figsize=(2.6 * len(panels), 5.0))
    for ax, (v, f, e, title) in zip(axes, panels, strict=True):
        v = np.asarray(v, np.float64)
        v = v - [v[:, 0].mean(), v[:, 1].mean(), 0.0]
        colors = None if e is None else error_colors(e, vmax=30.0)
        ax.imshow(render(v, f, view="front", size=(260, 400), extent=ext, colors=colors))
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.text(
        0.5,
        0.02,
        "anny's 'notoes' mesh; error against the exact truth, mm: white-blue 0, yellow 15, red 30 "
        "or more",
        ha="center",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.05, 1, 0.9))
    fig.savefig(out, dpi=80)
    print(
        f"wrote {out}: standing {e_both.mean():.1f}, template {e_t.mean():.1f}, sitting read-back "
        f"{e_read.mean():.1f}, through it {e_s.mean():.1f} mm"
    )


def main() -> None:
    what = sys.argv[1] if len(sys.argv) > 1 else "correspondence"
    n = int(sys.argv[2]) if len(sys.argv) > 2 and sys.argv[2].isdigit() else None
    if what == "correspondence":
        correspondence(n or 2, *(sys.argv[3].split(","),) if len(sys.argv) > 3 else ())
    elif what == "transfer":
        transfer(n or 12)
    elif what == "through":
        through(n or 12)
    elif what == "dressed":
        dressed()
    elif what == "frames":
        pairs = Pairs()
        ident, src = identities(pairs, 2, 23)
        frame_cost(pairs, pairs.foreign.faces, src, pairs.template.generate([ident], [{}])[0])
    elif what == "picture":
        picture(sys.argv[2] if len(sys.argv) > 2 else "docs/foreign_topology.png")
    else:
        raise SystemExit(
            f"unknown benchmark {what!r}: correspondence, transfer, through, frames, dressed, "
            "picture"
        )


if __name__ == "__main__":
    main()
