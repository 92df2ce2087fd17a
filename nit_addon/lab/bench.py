"""`nit bench`: speed and memory figures on this machine (benchmarks print figures; tests never
time)."""

from __future__ import annotations

import platform
import resource
import time

import numpy as np
import torch


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * float(np.median(times))


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    return f"{cpu}, {torch.get_num_threads()} torch threads, torch {torch.__version__}"


def bench_prior(repeats: int = 20) -> dict:
    """Rotation prior on 13,718-vertex bodies: factorising an identity, then one pose source."""
    from .. import prior_transfer
    from ..prior import RotationPrior
    from ..template import load_template

    t = load_template()
    rng = np.random.default_rng(0)
    identity = t.neutral * np.array([1.08, 1.1, 0.97], dtype=np.float32)
    source = t.neutral + rng.normal(scale=0.002, size=t.neutral.shape).astype(np.float32)
    out = {}
    for backend, label in (("scipy", ""), ("numpy", ", numpy only (Blender without SciPy)")):
        prior = RotationPrior(identity, backend=backend)
        prior.pose_like(source)  # warm-up
        out |= {
            f"prior factorise an identity{label} (ms)": _median_ms(
                lambda b=backend: RotationPrior(identity, backend=b), max(3, repeats // 4)
            ),
            f"prior one frame once factorised{label} (ms)": _median_ms(
                lambda p=prior: p.pose_like(source), repeats
            ),
        }
    # the front door: checks both bodies, finds the identity's factorisation in its cache
    prior_transfer(source, identity)
    out["prior_transfer, a repeated identity (ms)"] = _median_ms(
        lambda: prior_transfer(source, identity), repeats
    )
    return out


def bench_network(weights=None, repeats: int = 10) -> dict:
    """The transfer API on 13,718-vertex bodies: feed-forward, refined (the default), fine-tuned,
    and fine-tuned and refined, with the identity already factorised; and a 100-frame sequence with
    one identity fine-tune."""
    from .. import WEIGHTS_PATH, load_model, new_model, transfer, transfer_sequence
    from ..samples import load_samples

    model = load_model(weights) if (weights or WEIGHTS_PATH.is_file()) else new_model().eval()
    s = load_samples()
    walk, ident = s["walk"], s["rest"]["Bruno"]
    transfer(walk[0], ident, finetune_steps=0, model=model)  # warm-up
    seq = np.concatenate([walk] * (100 // len(walk) + 1))[:100]
    t = time.perf_counter()
    transfer_sequence(seq, ident, finetune="identity", model=model)
    seq_s = time.perf_counter() - t
    # beyond the fine-tune every frame runs feed-forward in batches: time exactly that part, as the
    # median over runs of the 100 frames with no fine-tune (subtracting a separately timed fine-tune
    # from the total swung by +-10 ms a frame between runs here)
    per_frame = _median_ms(
        lambda: transfer_sequence(seq, ident, finetune="none", model=model), 3
    ) / len(seq)

    def one(steps, refine):
        return lambda: transfer(walk[3], ident, finetune_steps=steps, model=model, refine=refine)

    return {
        "transfer feed-forward (ms)": _median_ms(one(0, False), repeats),
        "transfer default: refined, no fine-tune (ms)": _median_ms(one(0, True), repeats),
        "transfer fine-tuned, 50 steps (s)": _median_ms(one(50, False), 3) / 1000,
        "transfer fine-tuned + refined (s)": _median_ms(one(50, True), 3) / 1000,
        "sequence of 100 frames, identity fine-tune (s)": seq_s,
        "sequence per frame beyond the fine-tune (ms)": per_frame,
        "untrained weights (timing only)": not (weights or WEIGHTS_PATH.is_file()),
    }


def bench_blender(frames: int = 100) -> dict:
    """``benchmarks/blender_retarget.py`` in a fresh background Blender process (the bpy wheel): the
    operator's seconds for evaluation, network and writing, shape keys and PC2, and peak memory. The
    core never imports bpy, so this runs it as a separate process."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "blender_retarget.py"
    if not script.is_file():
        raise FileNotFoundError(
            f"{script} is not here: `nit bench --blender` runs from a source checkout"
        )
    r = subprocess.run([sys.executable, str(script), str(frames)], capture_output=True, text=True)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("NIT-BENCH ")]
    if r.returncode or not line:
        raise RuntimeError(
            f"the Blender benchmark failed (exit {r.returncode}): {r.stderr[-2000:]}"
        )
    out = json.loads(line[-1][len("NIT-BENCH ") :])
    title = f"blender: {frames} frames, {out['finetune']} fine-tune"
    flat = {title: "background mode, one retarget_animation call"}
    for mode in ("SHAPE_KEYS", "PC2"):
        for k, v in out[mode].items():
            flat[f"blender {mode.lower()}: {k}"] = float(v)
    return flat


def run(weights=None, blender: bool = False) -> dict:
    figures = {"machine": machine(), **bench_prior(), **bench_network(weights)}
    if blender:
        figures.update(bench_blender())
    figures["peak resident memory (MB)"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for k, v in figures.items():
        print(f"{k:40s} {v:.1f}" if isinstance(v, float) else f"{k:40s} {v}")
    return figures
