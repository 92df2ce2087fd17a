"""The network's weights: a new network on the shipped template, and safetensors files with the
model config and a model card in their metadata. A weights file never runs code: nothing here
unpickles anything."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from .caches import LRUCache
from .files import atomic_path
from .model import NIT, ModelConfig
from .template import ASSETS, load_template
from .tensors import freeze

WEIGHTS_PATH = ASSETS / "nit_weights.safetensors"
FORMAT = "nit-weights 1"


class WeightsError(ValueError):
    """A weights file that is missing, corrupt, or made for another model."""


def new_model(config: ModelConfig | None = None) -> NIT:
    """An untrained network (the default ModelConfig unless given) on the shipped template's
    hierarchy."""
    return NIT(config or ModelConfig(), load_template().levels)


def save_model(model: NIT, path: str | Path, card: dict | None = None) -> Path:
    """Write weights as safetensors, with the model config and an optional model card in the
    metadata; whole or not at all."""
    from safetensors.torch import save_file

    meta = {"format": FORMAT, "config": json.dumps(model.config.to_dict())}
    if card:
        meta["card"] = json.dumps(card)
    with atomic_path(path) as tmp:
        save_file(
            {k: v.contiguous() for k, v in model.state_dict().items()}, str(tmp), metadata=meta
        )
    return Path(path)


_MODELS: LRUCache[NIT] = LRUCache(2)


def digest(model: NIT) -> str:
    """A hex digest of a network's parameters (its state, not its file): which network a
    corrector fitted on its readings belongs to (``skinning.turn_corrector``). About 3 ms."""
    h = hashlib.sha256()
    for name, value in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(value.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def load_model(path: str | Path | None = None, device: str = "cpu") -> NIT:
    """The network of a weights file (the shipped weights by default) on ``device``, frozen.

    Loaded once per file, version of the file and device: the same object comes back until the file
    changes, so treat it as read-only (fine-tuning works on a copy). Raises WeightsError (a
    ValueError) that says what is wrong with a missing, corrupt or mismatched file, and ValueError
    for a device that torch cannot use."""
    path = Path(path) if path is not None else WEIGHTS_PATH
    if not path.is_file():
        raise WeightsError(f"no weights file at {path}")
    if device != "cpu":
        import torch

        if device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"the network was asked to run on {device!r}, but torch sees no GPU")
    stat = os.stat(path)
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size, device)
    return _MODELS.get(key, lambda: _read(path).to(device))


def _read(path: Path) -> NIT:
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    except (SafetensorError, OSError, ValueError) as e:
        raise WeightsError(f"{path} is not a readable safetensors weights file ({e})") from e
    import torch

    broken = [
        k for k, v in tensors.items() if v.is_floating_point() and not torch.isfinite(v).all()
    ]
    if broken:
        raise WeightsError(
            f"{path} holds NaN or infinite weights ({len(broken)} tensors, first: {broken[0]}): "
            "it would give no usable result"
        )
    if meta.get("format") != FORMAT or "config" not in meta:
        raise WeightsError(
            f"{path} is a safetensors file but not NIT weights (no '{FORMAT}' metadata)"
        )
    try:
        cfg = json.loads(meta["config"])
        cfg["channels"] = tuple(cfg["channels"])
        model = new_model(ModelConfig(**cfg))
        model.load_state_dict(tensors, strict=True)
    except (TypeError, ValueError, RuntimeError, KeyError) as e:
        raise WeightsError(f"{path} does not match this version of the NIT network: {e}") from e
    return freeze(model)


def model_card(path: str | Path | None = None) -> dict:
    """The model card stored with a weights file ({} when it has none)."""
    from safetensors import SafetensorError, safe_open

    path = Path(path) if path is not None else WEIGHTS_PATH
    try:
        with safe_open(str(path), framework="pt") as f:
            return json.loads((f.metadata() or {}).get("card", "{}"))
    except (SafetensorError, OSError, ValueError) as e:
        raise WeightsError(f"{path} is not a readable safetensors weights file ({e})") from e
