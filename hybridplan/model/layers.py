"""Building blocks shared by the decoder and the heads: fused attention, a residual block, embeddings."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from hybridplan.model.encoders import mlp

SINE_FREQS = 8


def sine_embed(x: torch.Tensor, freqs: int = SINE_FREQS) -> torch.Tensor:
    """Sin/cos features of values in about [-1, 1] at frequencies π·2^k, k < freqs (last dim grows ×2·freqs)."""
    f = math.pi * (2.0 ** torch.arange(freqs, device=x.device, dtype=x.dtype))
    a = x[..., None] * f
    return torch.cat([a.sin(), a.cos()], dim=-1).flatten(-2)


def timestep_embed(t: torch.Tensor, d: int) -> torch.Tensor:
    half = d // 2
    f = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    a = t.float()[:, None] * f[None]
    return torch.cat([a.sin(), a.cos()], dim=-1)


class Attention(nn.Module):
    """Multi-head attention (batch first) on `scaled_dot_product_attention`, with a key padding mask
    (True = padding). Every key set holds an unmasked token, so no row is empty."""

    def __init__(self, d: int, heads: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.dropout = dropout
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)

    def forward(self, query: torch.Tensor, keys: torch.Tensor, key_padding_mask: torch.Tensor | None = None):
        b, nq, d = query.shape
        h = self.heads
        q = self.q(query).view(b, nq, h, d // h).transpose(1, 2)
        k, v = self.kv(keys).view(b, keys.shape[1], 2, h, d // h).permute(2, 0, 3, 1, 4)
        mask = None if key_padding_mask is None else ~key_padding_mask[:, None, None, :]
        o = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=self.dropout if self.training else 0.0)
        return self.out(o.transpose(1, 2).reshape(b, nq, d))


class Block(nn.Module):
    """Post-norm residual sub-layer: `norm(x + dropout(f(x, ...)))`."""

    def __init__(self, d: int, inner: nn.Module, dropout: float):
        super().__init__()
        self.inner = inner
        self.norm = nn.LayerNorm(d)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, *args, **kwargs) -> torch.Tensor:
        return self.norm(x + self.drop(self.inner(x, *args, **kwargs)))


class CrossAttention(Block):
    def __init__(self, d: int, heads: int, dropout: float):
        super().__init__(d, Attention(d, heads, dropout), dropout)


class FeedForward(Block):
    def __init__(self, d: int, mult: int, dropout: float):
        net = mlp([d, d * mult, d])
        super().__init__(d, _Unary(net), dropout)


class _Unary(nn.Module):
    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, x):
        return self.net(x)
