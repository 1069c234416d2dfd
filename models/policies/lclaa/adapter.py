"""The LCLAA adapter, stage by stage as the paper's appendix writes it (symbols in the comments).

X0 = V Wp + bp                     PatchContext   (project patches to H)
X  = LayerNorm(X0 + MHSA(X0))      PatchContext   (contextualise)
s_i = g([x_i ; T Ws + bs])         LanguageScore  (text-conditioned relevance)
alpha = softmax(s / tau)           LanguageScore  (+ Gumbel noise in training, optional)
x_bar = sum_i alpha_i x_i          Bottleneck
Q0 = [T Wq + bq ; q1 .. qM]        QueryRefine    (text query + M learnable)
Q(b+1) = CAB(Q(b), x_bar)          QueryRefine    (B blocks: cross-attention + FFN)
h = g * h_tilde + (1 - g) * t      GatedFusion    (h_tilde = flat(Q) W, t = T Wt)
z_hat = MLP(h)                     in LCLAAAdapter.project
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class PatchContext(nn.Module):
    """X = LayerNorm(X0 + MHSA(X0)), X0 = V Wp + bp.

    MHSA is ``self.mhsa``'s function over its parameters, computed in training and at inference alike as one biased
    projection to Q, K, V, ``scaled_dot_product_attention`` (with the module's attention dropout in training) and
    the output projection (``fused_self_attention``): what nn.MultiheadAttention itself computes in training with
    ``need_weights=False``, without the separate bias-and-reshape pass of its inference kernel (9.7-12.1 -> 9.2 ms
    at batch 8 of 64 patches x 512, one thread). Equal to ``self.mhsa(X0, X0, X0)``, values and gradients, to
    float rounding (tests/models/policies/test_lclaa_attention.py)."""

    def __init__(self, image_dim: int, hidden_dim: int, num_heads: int, dropout: float):
        super().__init__()
        self.proj = nn.Linear(image_dim, hidden_dim)  # Wp, bp
        self.mhsa = nn.MultiheadAttention(hidden_dim, num_heads, dropout=dropout, batch_first=True)
        self.norm = nn.LayerNorm(hidden_dim)

    def forward(self, patches: torch.Tensor) -> torch.Tensor:
        x0 = self.proj(patches)  # X0: (B, N, H)
        return self.norm(x0 + self.fused_self_attention(x0))

    def fused_self_attention(self, x: torch.Tensor) -> torch.Tensor:
        """MHSA(X, X, X) of ``self.mhsa`` (its attention dropout in training), as SDPA over one QKV projection."""
        mhsa = self.mhsa
        batch, tokens, hidden = x.shape
        heads = mhsa.num_heads
        qkv = F.linear(x, mhsa.in_proj_weight, mhsa.in_proj_bias).view(batch, tokens, 3, heads, hidden // heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)  # each (B, heads, N, H / heads)
        out = F.scaled_dot_product_attention(q, k, v, dropout_p=mhsa.dropout if self.training else 0.0)
        return mhsa.out_proj(out.transpose(1, 2).reshape(batch, tokens, hidden))


class LanguageScore(nn.Module):
    """alpha = softmax(g([x_i ; T Ws + bs]) / tau) over the N patches.

    g's first layer acts on the concatenation [x_i ; T~], i.e. W [x_i ; T~] = Wx x_i + Wt T~: the text half
    is computed once per sample instead of once per patch (same function and parameter count, ~1/4 fewer
    multiply-adds for the adapter at SigLIP2-base dims)."""

    def __init__(self, text_dim: int, hidden_dim: int, score_hidden_dim: int, temperature: float, gumbel: bool):
        super().__init__()
        self.text_proj = nn.Linear(text_dim, hidden_dim)  # Ws, bs -> T~
        self.g_patch = nn.Linear(hidden_dim, score_hidden_dim)  # g, first layer, x_i half (with its bias)
        self.g_text = nn.Linear(hidden_dim, score_hidden_dim, bias=False)  # g, first layer, T~ half
        self.g_out = nn.Sequential(nn.GELU(), nn.Linear(score_hidden_dim, 1))  # g, the rest
        self.temperature, self.gumbel = temperature, gumbel

    def forward(self, x: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        t_tilde = self.text_proj(text)  # T~
        s = self.g_out(self.g_patch(x) + self.g_text(t_tilde).unsqueeze(1)).squeeze(-1)  # s = g([x_i ; T~]): (B, N)
        if self.gumbel and self.training:
            s = s - torch.log(-torch.log(torch.rand_like(s).clamp_min(1e-9)).clamp_min(1e-9))  # + Gumbel(0, 1)
        return F.softmax(s / self.temperature, dim=-1)  # alpha: (B, N)


class Bottleneck(nn.Module):
    """x_bar = sum_i alpha_i x_i (a convex combination: one token)."""

    def forward(self, x: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
        return torch.einsum("bn,bnh->bh", alpha, x).unsqueeze(1)  # x_bar: (B, 1, H)


class CrossAttentionBlock(nn.Module):
    """Q <- LN(Q + CrossAttn(Q, KV)); Q <- LN(Q + FFN(Q)).

    Over one key (the paper's bottleneck: KV = x_bar) every query's softmax is exactly 1, so CrossAttn(Q, x_bar)
    is out_proj(v_proj(x_bar)) for every query: computed so, on one token, without the query and key projections
    (``single_key_attention``), in training and at inference alike. It is nn.MultiheadAttention's function with its
    parameters (so every checkpoint loads), values and gradients to float rounding (the softmax of one score has
    zero gradient, so the query and key projections get exactly zero from either); attention dropout in training
    drops or rescales that one weight per query and head, as the module's would. Over several keys (``attend=
    "patches"``) the block calls ``self.attn`` itself."""

    def __init__(self, hidden_dim: int, num_heads: int, ffn_multiplier: int, dropout: float):
        super().__init__()
        self.attn = nn.MultiheadAttention(hidden_dim, num_heads, dropout=dropout, batch_first=True)
        self.norm1 = nn.LayerNorm(hidden_dim)
        self.ffn = nn.Sequential(
            nn.Linear(hidden_dim, ffn_multiplier * hidden_dim),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(ffn_multiplier * hidden_dim, hidden_dim),
        )
        self.norm2 = nn.LayerNorm(hidden_dim)

    def forward(self, q: torch.Tensor, kv: torch.Tensor) -> torch.Tensor:
        if kv.shape[1] == 1:
            attended = self.single_key_attention(kv, q.shape[1])  # (B, 1, H) for every query, (B, Q, H) if dropped
        else:
            attended = self.attn(q, kv, kv, need_weights=False)[0]
        q = self.norm1(q + attended)
        return self.norm2(q + self.ffn(q))

    def single_key_attention(self, kv: torch.Tensor, num_queries: int = 1) -> torch.Tensor:
        """CrossAttn(Q, KV) for a single key/value token KV (B, 1, H) and ``num_queries`` queries: out_proj(v_proj(KV))
        (B, 1, H), whatever Q; in training with attention dropout, per query (B, num_queries, H)."""
        attn = self.attn
        batch, _, hidden = kv.shape
        v = F.linear(kv, attn.in_proj_weight[2 * hidden :], attn.in_proj_bias[2 * hidden :])  # (B, 1, H)
        if self.training and attn.dropout > 0:  # dropout of each query's one attention weight (1), per head
            heads = attn.num_heads
            weights = F.dropout(v.new_ones(batch, num_queries, heads, 1), attn.dropout)
            v = (v.view(batch, 1, heads, hidden // heads) * weights).reshape(batch, num_queries, hidden)
        return attn.out_proj(v)


class QueryRefine(nn.Module):
    """Q0 = [T Wq + bq ; q1 .. qM], then B cross-attention blocks over the keys/values."""

    def __init__(
        self,
        text_dim: int,
        hidden_dim: int,
        num_queries: int,
        num_blocks: int,
        num_heads: int,
        ffn_multiplier: int,
        dropout: float,
    ):
        super().__init__()
        self.text_query = nn.Linear(text_dim, hidden_dim)  # Wq, bq -> q0
        self.queries = nn.Parameter(torch.randn(num_queries, hidden_dim) * 0.02)  # q1 .. qM
        self.blocks = nn.ModuleList(
            CrossAttentionBlock(hidden_dim, num_heads, ffn_multiplier, dropout) for _ in range(num_blocks)
        )

    def forward(self, text: torch.Tensor, kv: torch.Tensor) -> torch.Tensor:
        q0 = self.text_query(text).unsqueeze(1)
        q = torch.cat([q0, self.queries.unsqueeze(0).expand(text.shape[0], -1, -1)], dim=1)  # Q0: (B, 1+M, H)
        for block in self.blocks:
            q = block(q, kv)
        return q


class GatedFusion(nn.Module):
    """h = g * h_tilde + (1 - g) * t, g = sigmoid(W [h_tilde ; t]), h_tilde = flat(Q) Wh, t = T Wt."""

    def __init__(self, text_dim: int, hidden_dim: int, num_tokens: int):
        super().__init__()
        self.h_tilde = nn.Linear(num_tokens * hidden_dim, hidden_dim)
        self.t = nn.Linear(text_dim, hidden_dim)
        self.gate = nn.Linear(2 * hidden_dim, hidden_dim)

    def forward(self, q: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        h_tilde, t = self.h_tilde(q.flatten(1)), self.t(text)
        g = torch.sigmoid(self.gate(torch.cat([h_tilde, t], dim=-1)))  # g in (0, 1)^H
        return g * h_tilde + (1.0 - g) * t


class LCLAAAdapter(nn.Module):
    """(V (B, N, D_img), T (B, D_txt)) -> (z_hat (B, out_dim), alpha (B, N))."""

    def __init__(
        self,
        image_dim: int,
        text_dim: int,
        out_dim: int,
        hidden_dim: int = 512,
        num_heads: int = 8,
        num_queries: int = 8,
        num_blocks: int = 2,
        ffn_multiplier: int = 4,
        score_hidden_dim: int = 512,
        score_temperature: float = 1.0,
        gumbel_noise: bool = False,
        attend: str = "bottleneck",
        dropout: float = 0.0,
    ):
        super().__init__()
        if attend not in ("bottleneck", "patches"):
            raise ValueError(f"attend: expected 'bottleneck' or 'patches', found {attend!r}")
        self.attend = attend
        self.context = PatchContext(image_dim, hidden_dim, num_heads, dropout)
        self.score = LanguageScore(text_dim, hidden_dim, score_hidden_dim, score_temperature, gumbel_noise)
        self.bottleneck = Bottleneck()
        self.refine = QueryRefine(text_dim, hidden_dim, num_queries, num_blocks, num_heads, ffn_multiplier, dropout)
        self.fuse = GatedFusion(text_dim, hidden_dim, num_queries + 1)
        self.project = nn.Sequential(nn.Linear(hidden_dim, hidden_dim), nn.GELU(), nn.Linear(hidden_dim, out_dim))

    def forward(self, patches: torch.Tensor, text: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.context(patches)  # X
        alpha = self.score(x, text)  # alpha
        x_bar = self.bottleneck(x, alpha)  # x_bar
        q = self.refine(text, x_bar if self.attend == "bottleneck" else x)  # Q(B)
        h = self.fuse(q, text)  # h
        return self.project(h), alpha  # z_hat, alpha

    @classmethod
    def from_config(cls, config, image_dim: int, text_dim: int, out_dim: int) -> LCLAAAdapter:  # noqa: ANN001
        return cls(
            image_dim,
            text_dim,
            out_dim,
            config.hidden_dim,
            config.num_heads,
            config.num_queries,
            config.num_blocks,
            config.ffn_multiplier,
            config.score_hidden_dim,
            config.score_temperature,
            config.gumbel_noise,
            config.attend,
            config.dropout,
        )
