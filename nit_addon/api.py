"""The Python API that Blender, the CLI and the benchmarks call: load_model, transfer,
transfer_sequence. Arrays are (13718, 3) float32 in metres on the template topology."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from .finetune import FinetuneConfig, iter_finetune
from .model import NIT, ModelConfig
from .prior import RotationPrior, _neutral_frames_inv, polar_rotation, triangle_frames
from .refine import combine, consensus, consensus_parts
from .template import ASSETS, load_template
from .validate import as_body

WEIGHTS_PATH = ASSETS / "nit_weights.safetensors"
DEFAULT_FINETUNE_STEPS = 50
DEFAULT_REFINE = True  # single transfers; sequences default to off (speed)
FINETUNE_MODES = ("identity", "frame", "none")
KEYFRAMES_FOR_IDENTITY_FINETUNE = 4  # motion set: 4 -> 7.0 mm, 8 -> 7.2 mm at twice the time


class WeightsError(ValueError):
    """A weights file that is missing, corrupt, or made for another model."""


def save_model(model: NIT, path: str | Path, card: dict | None = None) -> Path:
    """Write weights as safetensors (never pickled code), with the model config and an optional
    model card in the metadata; atomically."""
    from safetensors.torch import save_file

    path = Path(path)
    meta = {"format": "nit-weights 1", "config": json.dumps(model.config.to_dict())}
    if card:
        meta["card"] = json.dumps(card)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        save_file(
            {k: v.contiguous() for k, v in model.state_dict().items()}, str(tmp), metadata=meta
        )
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_model(path: str | Path | None = None) -> NIT:
    """Load a network; the shipped weights by default. Raises WeightsError (a ValueError) that says
    what is wrong with a missing, corrupt or mismatched file. Never unpickles anything."""
    from safetensors import SafetensorError, safe_open

    path = Path(path) if path is not None else WEIGHTS_PATH
    if not path.is_file():
        raise WeightsError(f"no weights file at {path}")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    except (SafetensorError, OSError, ValueError) as e:
        raise WeightsError(f"{path} is not a readable safetensors weights file ({e})") from e
    if meta.get("format") != "nit-weights 1" or "config" not in meta:
        raise WeightsError(
            f"{path} is a safetensors file but not NIT weights (no 'nit-weights 1' metadata)"
        )
    try:
        cfg = json.loads(meta["config"])
        cfg["channels"] = tuple(cfg["channels"])
        model = NIT(ModelConfig(**cfg))
        model.load_state_dict(tensors, strict=True)
    except (TypeError, ValueError, RuntimeError, KeyError) as e:
        raise WeightsError(f"{path} does not match this version of the NIT network: {e}") from e
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model


def model_card(path: str | Path | None = None) -> dict:
    """The model card stored with a weights file."""
    from safetensors import safe_open

    with safe_open(str(Path(path) if path else WEIGHTS_PATH), framework="pt") as f:
        return json.loads((f.metadata() or {}).get("card", "{}"))


_DEFAULT: dict[str, NIT] = {}


def _default_model() -> NIT:
    if "model" not in _DEFAULT:
        _DEFAULT["model"] = load_model()
    return _DEFAULT["model"]


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def facing(verts: np.ndarray) -> tuple[float, np.ndarray]:
    """(yaw about Z in radians, pelvis joint) of a body: where its pelvis faces, from the mean
    rotation of the hip and belly triangles against the neutral body. Pitch and roll do not disturb
    it."""
    t = load_template()
    names = t.part_names
    parts = [names.index(p) for p in ("hips", "belly")]
    tri = np.flatnonzero(np.isin(t.part_labels[t.faces[:, 0]], parts))
    f = triangle_frames(np.asarray(verts, dtype=np.float64), t.faces[tri])
    r = polar_rotation((f @ _neutral_frames_inv(t)[tri]).mean(0, keepdims=True))[0]
    fwd = r @ np.array([0.0, -1.0, 0.0])
    return float(np.arctan2(fwd[0], -fwd[1])), t.pelvis(verts)


def _canonical(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(body turned to face -Y with its pelvis at the origin, rotation back, pelvis) for one
    body."""
    yaw, pelvis = facing(verts)
    back = _rot_z(yaw)  # canonical -> world, as column vectors
    return (verts - pelvis) @ back, back, pelvis  # row vectors: x @ back == back.T @ x


_PRIORS: dict[bytes, RotationPrior] = {}
_PRIOR_CACHE_SIZE = 4


def _prior_for(identity: np.ndarray) -> RotationPrior:
    """The identity's factorised prior, kept for the last few identities: retargeting frame after
    frame, or calling transfer() again with the same target, factorises once."""
    import hashlib

    key = hashlib.sha1(np.ascontiguousarray(identity).tobytes()).digest()
    if key not in _PRIORS:
        while len(_PRIORS) >= _PRIOR_CACHE_SIZE:
            _PRIORS.pop(next(iter(_PRIORS)))
        _PRIORS[key] = RotationPrior(identity)
    return _PRIORS[key]


def _run_chunks(
    model: NIT,
    sources: np.ndarray,
    identity: np.ndarray,
    mode: str,
    steps: int,
    chunk: int = 16,
    refine: bool = False,
    reference: str | None = None,
):
    """Core batch transfer in the canonical frame, as a generator of (first frame, (n, V, 3)
    results). sources (T, V, 3), identity (V, 3) canonical. The fine-tune for mode "identity" runs
    before the first chunk; mode "frame" yields frame by frame. Between fine-tune steps it yields
    (None, (steps done, steps)) so that a caller can show progress or stop. ``refine`` replaces each
    network answer by the consensus of ``refine.consensus`` (four network passes and a solve)."""
    cfg = (
        FinetuneConfig(steps=steps)
        if reference is None
        else FinetuneConfig(steps=steps, reference=reference)
    )
    to_consensus = steps > 0 and mode != "none" and cfg.reference == "consensus"
    uses_prior = model.config.base == "prior"
    prior = _prior_for(identity) if uses_prior or refine or to_consensus else None
    dev = next(model.parameters()).device  # the network's device; the prior runs on the CPU
    ident_t = torch.from_numpy(identity.astype(np.float32)).to(dev)
    src_t = torch.from_numpy(sources.astype(np.float32)).to(dev)

    def bases(idx) -> np.ndarray | None:
        return np.stack([prior.pose_like(sources[k]) for k in idx]) if uses_prior else None

    def tensor(x: np.ndarray | None) -> torch.Tensor | None:
        return None if x is None else torch.from_numpy(x.astype(np.float32)).to(dev)

    def direct(net: NIT, s: int, e: int, b: np.ndarray | None, z=None) -> np.ndarray:
        with torch.no_grad():
            zz = None if z is None else z.expand(e - s, -1)
            return (
                net(src_t[s:e], ident_t[None].expand(e - s, -1, -1), base=tensor(b), z=zz)
                .cpu()
                .numpy()
            )

    def tune(idx: np.ndarray, b: np.ndarray | None, parts=None):
        """Fine-tune on the frames idx; returns the tuned copy (through ``yield from``)."""
        target = None
        if to_consensus:
            refined = (
                combine(parts)
                if parts is not None
                else consensus(model, sources[idx], identity, prior, b)
            )
            target = tensor(refined)
        return (yield from _tuning(model, src_t[idx], ident_t, tensor(b), cfg, target))

    if mode == "frame" and steps > 0:
        for k in range(len(sources)):
            b = bases([k])
            parts = (
                consensus_parts(model, sources[k : k + 1], identity, prior, b)
                if refine or to_consensus
                else None
            )
            tuned = yield from tune(np.array([k]), b, parts)
            out = direct(tuned, k, k + 1, b)
            if (
                refine
            ):  # the tuned copy answers the direct question; the other three stay as they were
                out = combine(parts, out)
            yield k, out.astype(np.float32)
        return
    net = model
    if mode == "identity" and steps > 0:
        keys = np.unique(
            np.linspace(
                0, len(sources) - 1, min(KEYFRAMES_FOR_IDENTITY_FINETUNE, len(sources))
            ).round()
        )
        keys = keys.astype(np.int64)
        net = yield from tune(keys, bases(keys))
    with torch.no_grad():
        z = net.encode(ident_t[None])
    for s in range(0, len(sources), chunk):
        e = min(s + chunk, len(sources))
        b = bases(range(s, e))
        if refine:
            parts = consensus_parts(model, sources[s:e], identity, prior, b)
            out = combine(parts, None if net is model else direct(net, s, e, b, z))
        else:
            out = direct(net, s, e, b, z)
        yield s, out.astype(np.float32)


def _tuning(model, sources, identity, bases, cfg, consensus=None):
    """Fine-tune, yielding (None, (done, total)) after every step; returns the tuned copy."""
    steps = iter_finetune(model, sources, identity, bases, cfg, consensus)
    while True:
        try:
            done = next(steps)
        except StopIteration as finished:
            return finished.value
        yield None, (done, cfg.steps)


def transfer(
    pose,
    identity,
    *,
    finetune_steps: int | None = None,
    model: NIT | None = None,
    refine: bool = DEFAULT_REFINE,
    _reference: str | None = None,
) -> np.ndarray:
    """The identity target's body in the pose source's pose.

    pose, identity: (13718, 3) arrays in metres on the template (the identity in any pose). The
    result (13718, 3) float32 sits where the pose source sits: translate the source or turn it about
    Z and the result follows. finetune_steps None means the default 50; 0 means no fine-tuning.
    refine: the consensus of four answers (``nit_addon.refine``), about 0.2 s more; with
    ``finetune_steps=0, refine=False`` it is the network's single feed-forward answer.
    """
    steps = DEFAULT_FINETUNE_STEPS if finetune_steps is None else int(finetune_steps)
    if steps < 0:
        raise ValueError(f"finetune_steps must be 0 or more, got {steps}")
    return transfer_sequence(
        np.asarray(pose)[None] if np.ndim(pose) == 2 else pose,
        identity,
        finetune="frame" if steps else "none",
        model=model,
        refine=refine,
        _steps=steps,
        _reference=_reference,
    )[0]


def transfer_sequence(
    poses,
    identity,
    *,
    finetune: str = "identity",
    model: NIT | None = None,
    refine: bool = False,
    _steps: int = DEFAULT_FINETUNE_STEPS,
    _reference: str | None = None,
) -> np.ndarray:
    """Every frame of a pose sequence (T, 13718, 3) with one identity; returns (T, 13718, 3)
    float32.

    finetune: "identity" fine-tunes once for the identity on up to 4 frames of the clip, then runs
    every frame feed-forward (batched); "frame" fine-tunes for every frame (the paper); "none" is
    feed-forward only. refine: each frame by consensus (``nit_addon.refine``), about 0.2 s a frame
    more; off by default for sequences, which then stay within 30 ms a frame.
    """
    chunks = [
        c
        for start, c in iter_transfer_sequence(
            poses,
            identity,
            finetune=finetune,
            model=model,
            refine=refine,
            _steps=_steps,
            _reference=_reference,
        )
        if start is not None
    ]
    return np.concatenate(chunks)


def iter_transfer_sequence(
    poses,
    identity,
    *,
    finetune: str = "identity",
    model: NIT | None = None,
    chunk: int = 16,
    refine: bool = False,
    _steps: int = DEFAULT_FINETUNE_STEPS,
    _reference: str | None = None,
):
    """``transfer_sequence`` as a generator of (first frame index, (n, 13718, 3) float32 results),
    so that a caller (the Blender operator) can show progress and stop between chunks; during
    fine-tuning it yields (None, (steps done, steps)) after every step. Every input is checked
    before any work."""
    if finetune not in FINETUNE_MODES:
        raise ValueError(f"finetune must be one of {', '.join(FINETUNE_MODES)}, got {finetune!r}")
    arr = np.asarray(poses)
    if arr.ndim != 3 or len(arr) == 0:
        raise ValueError(f"poses: expected an array of shape (frames, 13718, 3), got {arr.shape}")
    frames = np.stack([as_body(f, f"pose source frame {k}") for k, f in enumerate(arr)])
    ident = as_body(identity, "identity target")
    model = model or _default_model()
    ident_c, _, _ = _canonical(ident.astype(np.float64))
    canon, backs, pelvises = zip(*(_canonical(f) for f in frames.astype(np.float64)), strict=True)
    for start, out_c in _run_chunks(
        model, np.stack(canon), ident_c, finetune, _steps, chunk, refine, _reference
    ):
        if start is None:
            yield None, out_c
            continue
        idx = range(start, start + len(out_c))
        out = np.stack(
            [
                o @ backs[k].T + pelvises[k]
                for o, k in zip(out_c.astype(np.float64), idx, strict=True)
            ]
        )
        yield start, out.astype(np.float32)


def morph(pose, identity_a, identity_b, weights, *, model: NIT | None = None) -> np.ndarray:
    """Bodies between two identities in one pose (the paper's Fig. 8): the identity codes of A and B
    are interpolated, z = (1 - w) z_A + w z_B, and decoded on the pose source. For a network whose
    offsets ride on the prior, the base is blended the same way between the prior of A and of B.

    pose, identity_a, identity_b: (13718, 3) metres on the template; weights: a sequence of w (0 is
    A, 1 is B; values outside [0, 1] extrapolate). Returns (len(weights), 13718, 3) float32, placed
    where the pose source is. Feed-forward: no fine-tuning.
    """
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if len(w) == 0 or not np.isfinite(w).all():
        raise ValueError("weights: expected one or more finite interpolation weights")
    src = as_body(pose, "pose source").astype(np.float64)
    ids = [
        as_body(x, f"identity {n}").astype(np.float64)
        for x, n in ((identity_a, "A"), (identity_b, "B"))
    ]
    model = model or _default_model()
    src_c, back, pelvis = _canonical(src)
    ids_c = [_canonical(x)[0] for x in ids]
    dev = next(model.parameters()).device

    def tensor(x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(x.astype(np.float32))[None].to(dev)

    src_t = tensor(src_c)
    with torch.no_grad():
        za, zb = (model.encode(tensor(x)) for x in ids_c)
        bases = [None, None]
        if model.config.base == "prior":
            bases = [tensor(_prior_for(x).pose_like(src_c)) for x in ids_c]
        out = np.empty((len(w), *src.shape), dtype=np.float32)
        for k, wk in enumerate(w):
            z = (1.0 - wk) * za + wk * zb
            base = None if bases[0] is None else (1.0 - wk) * bases[0] + wk * bases[1]
            out[k] = model(src_t, src_t, base=base, z=z)[0].cpu().numpy()
    return (out.astype(np.float64) @ back.T + pelvis).astype(np.float32)
