"""The identity-transfer network of section 3.1, SpiralNet++-style.

Encoder: spiral convolutions pooling down the template hierarchy (levels 1-4) to an identity code z.
Decoder: spiral convolutions unpooling back up to level 1, with the pose source's xyz at that level
concatenated before every convolution; it outputs per-vertex offsets. The result is a base mesh plus
those offsets (eq. 2): the source itself (the paper's form, ``base="source"``) or the rotation prior
(``base="prior"``, M̃ = Dec(z, M_init) + M_init), in which case the decoder sees M_init's xyz as
well as the source's at every level. Offsets are predicted at level 1 (the paper's 2,297 vertices)
and carried to the 13,718 template vertices by the barycentric up-sampling matrix.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import torch
from torch import nn

from .geometry import scipy_to_torch, sparse_apply
from .template import Level


@dataclass(frozen=True)
class ModelConfig:
    channels: tuple[int, ...] = (16, 32, 64, 64)  # feature channels at levels 1, 2, 3, 4
    latent: int = 64  # size of the identity code z
    base: str = "prior"  # what the offsets are added to: "prior" (M_init) or "source" (eq. 2)

    def to_dict(self) -> dict:
        return asdict(self)


class SpiralConv(nn.Module):
    """One spiral convolution: gather each vertex's fixed-length spiral, then one Linear."""

    def __init__(self, c_in: int, c_out: int, spirals: torch.Tensor):
        super().__init__()
        self.register_buffer("spirals", spirals.long(), persistent=False)
        self.linear = nn.Linear(c_in * spirals.shape[1], c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, V, C_in) -> (B, V, C_out)
        b, v, _ = x.shape
        return self.linear(x[:, self.spirals.reshape(-1)].reshape(b, v, -1))


class Resample(nn.Module):
    """The sparse matrices between one level of the hierarchy and the next finer one: ``down``
    (V_l, V_l-1) keeps the coarser level's vertices, ``up`` (V_l-1, V_l) spreads back
    barycentrically. Buffers, not weights: they come from the template, not from training."""

    def __init__(self, down: torch.Tensor, up: torch.Tensor):
        super().__init__()
        self.register_buffer("down", down, persistent=False)
        self.register_buffer("up", up, persistent=False)


class NIT(nn.Module):
    """The network on the hierarchy it is given: ``levels`` are the template's levels 0 (full
    resolution) to at least ``len(config.channels)`` (``Template.levels``), each with its spirals
    and its sampling matrices from the finer level."""

    def __init__(self, config: ModelConfig, levels: Sequence[Level]):
        super().__init__()
        if config.base not in ("prior", "source"):
            raise ValueError(f"base must be 'prior' or 'source', got {config.base!r}")
        self.config = config
        n_levels = len(config.channels)
        if len(levels) < n_levels + 1:
            raise ValueError(
                f"the hierarchy has {len(levels) - 1} coarse levels, the model needs {n_levels}"
            )
        # resample[l - 1] maps level l-1 -> l (down) and back (up), for l = 1 .. n_levels
        self.resample = nn.ModuleList(
            Resample(scipy_to_torch(levels[lvl].down), scipy_to_torch(levels[lvl].up))
            for lvl in range(1, n_levels + 1)
        )
        sp = [torch.from_numpy(levels[k].spirals) for k in range(n_levels + 1)]
        ch = config.channels
        n_last = len(levels[n_levels].vertices)

        self.enc = nn.ModuleList(
            SpiralConv(c_in, c_out, sp[k + 1])
            for k, (c_in, c_out) in enumerate(zip((3, *ch[:-1]), ch, strict=True))
        )
        self.to_z = nn.Linear(n_last * ch[-1], config.latent)
        self.from_z = nn.Linear(config.latent, n_last * ch[-1])
        # decoder convs from the coarsest level up; each sees its features plus the source's xyz
        dec_out = (*reversed(ch[:-1]), ch[0])
        dec_in = (ch[-1], *reversed(ch[:-1]))
        # xyz of the source, and of M_init when it is the base
        cond = 6 if config.base == "prior" else 3
        self.dec = nn.ModuleList(
            SpiralConv(c_in + cond, c_out, sp[n_levels - k])
            for k, (c_in, c_out) in enumerate(
                list(zip(dec_in, dec_out, strict=True))[: n_levels - 1]
            )
        )
        self.dec_l1 = SpiralConv(ch[0] + cond, ch[0], sp[1])
        self.out = SpiralConv(ch[0] + cond, 3, sp[1])
        nn.init.zeros_(self.out.linear.weight)  # start from the base mesh itself
        nn.init.zeros_(self.out.linear.bias)
        self.act = nn.ELU()
        self.n_levels = n_levels
        self.n_last = n_last

    def down(self, lvl: int) -> torch.Tensor:
        """The (V_lvl, V_lvl-1) down-sampling matrix onto level ``lvl``."""
        return self.resample[lvl - 1].down

    def up(self, lvl: int) -> torch.Tensor:
        """The (V_lvl-1, V_lvl) up-sampling matrix from level ``lvl``."""
        return self.resample[lvl - 1].up

    def pyramid(self, full: torch.Tensor) -> list[torch.Tensor]:
        """(B, 13718, 3) -> [level 1, ..., level n] vertex positions, each centred on its mean."""
        x = full - full.mean(dim=1, keepdim=True)
        out = []
        for lvl in range(1, self.n_levels + 1):
            x = sparse_apply(self.down(lvl), x)
            out.append(x)
        return out

    def encode(self, identity: torch.Tensor) -> torch.Tensor:
        """(B, 13718, 3) identity target in any pose -> (B, latent) identity code z."""
        x = self.pyramid(identity)[0]
        for k, conv in enumerate(self.enc):
            x = self.act(conv(x))
            if k + 1 < self.n_levels:
                x = sparse_apply(self.down(k + 2), x)
        return self.to_z(x.reshape(len(x), -1))

    def decode_offsets(self, z: torch.Tensor, conditioning: list[torch.Tensor]) -> torch.Tensor:
        """(B, latent), the conditioning pyramid (``condition``) -> (B, V_1, 3) offsets at level
        1."""
        x = self.act(self.from_z(z)).reshape(len(z), self.n_last, -1)
        for k, conv in enumerate(self.dec):
            lvl = self.n_levels - k
            x = self.act(conv(torch.cat([x, conditioning[lvl - 1]], dim=-1)))
            x = sparse_apply(self.up(lvl), x)
        x = self.act(self.dec_l1(torch.cat([x, conditioning[0]], dim=-1)))
        return self.out(torch.cat([x, conditioning[0]], dim=-1))

    def condition(self, source: torch.Tensor, base: torch.Tensor | None) -> list[torch.Tensor]:
        """What the decoder sees at every level: the source's xyz, and M_init's for a prior-based
        model. source, base: (B, 13718, 3); each is centred on its own mean (translation
        invariance)."""
        pyr = self.pyramid(source)
        if self.config.base == "prior":
            pyr = [torch.cat(pair, dim=-1) for pair in zip(pyr, self.pyramid(base), strict=True)]
        return pyr

    def forward(
        self,
        source: torch.Tensor,
        identity: torch.Tensor,
        base: torch.Tensor | None = None,
        z: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Transfer at full resolution. source, identity, base: (B, 13718, 3) metres; base is M_init
        (required for base="prior", ignored for "source"); z skips the encoder (morphing).
        Returns (B, 13718, 3)."""
        if self.config.base == "source":
            base = source
        elif base is None:
            raise ValueError("this model adds its offsets to the rotation prior: pass base=M_init")
        z = self.encode(identity) if z is None else z
        offsets = self.decode_offsets(z, self.condition(source, base))
        return base + sparse_apply(self.up(1), offsets)

    def forward_level1(self, source, identity, base=None):
        """The same at level 1 only, for training: returns (prediction (B, V_1, 3), z). base is the
        full-resolution M_init for a prior-based model."""
        z = self.encode(identity)
        offsets = self.decode_offsets(z, self.condition(source, base))
        base_l1 = sparse_apply(self.down(1), source if self.config.base == "source" else base)
        return base_l1 + offsets, z
