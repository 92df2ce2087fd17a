"""`nit bench`: speed and memory figures on this machine (benchmarks print figures; tests never time)."""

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
    from .prior import RotationPrior
    from .template import load_template

    t = load_template()
    rng = np.random.default_rng(0)
    identity = t.neutral * np.array([1.08, 1.1, 0.97], dtype=np.float32)
    source = t.neutral + rng.normal(scale=0.002, size=t.neutral.shape).astype(np.float32)
    prior = RotationPrior(identity)
    prior.pose_like(source)  # warm-up
    return {
        "prior factorise an identity (ms)": _median_ms(lambda: RotationPrior(identity), max(3, repeats // 4)),
        "prior one frame once factorised (ms)": _median_ms(lambda: prior.pose_like(source), repeats),
        "peak resident memory (MB)": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def run() -> dict:
    figures = {"machine": machine(), **bench_prior()}
    for k, v in figures.items():
        print(f"{k:40s} {v:.1f}" if isinstance(v, float) else f"{k:40s} {v}")
    return figures
