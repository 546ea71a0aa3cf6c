"""Post-norm Transformer encoder-decoder of DETR, batch-first.

* Encoder layer: self-attention with the fixed positional encoding added to queries and keys
  (not values) in every layer, then a ReLU feed-forward block; residual + LayerNorm after each.
* Decoder layer: self-attention among the N object slots with the learnable object queries
  (``query_pos``) added to queries and keys, cross-attention to the encoder memory (queries +
  ``query_pos``, keys + positional encoding), then the feed-forward block. The decoder input is
  zeros; the object queries enter only through ``query_pos``, in every layer (with query
  selection, :mod:`yolopose.models.query_selection`, both come from the selected tokens).
* The decoder returns the output of every layer after a shared final LayerNorm, stacked, so
  that the heads can be applied to each for the auxiliary losses.
"""

from __future__ import annotations

import torch
from torch import nn

from yolopose.models.dropout import Dropout


class FeedForward(nn.Module):
    """x -> LayerNorm(x + Dropout(W2 Dropout(ReLU(W1 x)))), (..., d) -> (..., d)."""

    def __init__(self, d_model: int, dim_feedforward: int, dropout: float):
        super().__init__()
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.dropout = Dropout(dropout)
        self.dropout_out = Dropout(dropout)
        self.norm = nn.LayerNorm(d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x + self.dropout_out(self.linear2(self.dropout(torch.relu(self.linear1(x))))))


class Attention(nn.Module):
    """Multi-head attention with residual + LayerNorm: (B, Lq, d) query -> (B, Lq, d).

    The parameters are ``nn.MultiheadAttention``'s (``attn.in_proj_*``, ``attn.out_proj.*``).
    Training on CPU computes the attention here (:meth:`attend`): with dropout, so that the
    attention weights' dropout draws its masks from numpy (:class:`yolopose.models.dropout.Dropout`;
    torch's ``bernoulli_`` on the encoder's (B, heads, HW, HW) weights costs 2 % of a ``small``
    step); under bf16 autocast, so that softmax(QK^T)V runs in float32: the CPU flash kernel's
    forward + backward takes 0.3-0.8 of bfloat16's time at the ``cpu`` preset's shapes
    (benchmarks/results/attention_precision.md).
    Everywhere else ``nn.MultiheadAttention`` runs, with the same result (tested).
    """

    def __init__(self, d_model: int, n_heads: int, dropout: float):
        super().__init__()
        self.attn = nn.MultiheadAttention(d_model, n_heads, dropout=dropout, batch_first=True)
        self.attn_dropout = Dropout(dropout)
        self.dropout = Dropout(dropout)
        self.norm = nn.LayerNorm(d_model)

    def forward(self, x: torch.Tensor, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, key_padding_mask: torch.Tensor | None = None) -> torch.Tensor:
        if self.training and q.device.type == "cpu" and (self.attn_dropout.threshold or torch.is_autocast_enabled("cpu")):
            out = self.attend(q, k, v, key_padding_mask)
        else:
            out = self.attn(q, k, v, key_padding_mask=key_padding_mask, need_weights=False)[0]
        return self.norm(x + self.dropout(out))

    def attend(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, key_padding_mask: torch.Tensor | None = None) -> torch.Tensor:
        """``nn.MultiheadAttention``'s computation on its parameters, weights dropped by ``attn_dropout``.

        (B, Lq, d) queries, (B, Lk, d) keys and values, optional (B, Lk) bool mask (True = ignore)
        -> (B, Lq, d).
        """
        heads = self.attn.num_heads
        (B, Lq, d), Lk = q.shape, k.shape[1]
        w, b = self.attn.in_proj_weight.chunk(3), self.attn.in_proj_bias.chunk(3)
        q, k, v = (nn.functional.linear(t, wi, bi).view(B, -1, heads, d // heads).transpose(1, 2)
                   for t, wi, bi in zip((q, k, v), w, b))  # (B, heads, L, d / heads)
        if self.attn_dropout.threshold:
            scores = (q * (d // heads) ** -0.5) @ k.transpose(-2, -1)  # (B, heads, Lq, Lk)
            if key_padding_mask is not None:
                scores = scores.masked_fill(key_padding_mask.view(B, 1, 1, Lk), float("-inf"))
            out = self.attn_dropout(scores.softmax(-1)) @ v  # (B, heads, Lq, d / heads)
        else:  # the attention core in float32 (the projections keep the caller's autocast)
            keep = None if key_padding_mask is None else ~key_padding_mask.view(B, 1, 1, Lk)
            with torch.autocast(q.device.type, enabled=False):
                out = nn.functional.scaled_dot_product_attention(q.float(), k.float(), v.float(), attn_mask=keep)
        return self.attn.out_proj(out.transpose(1, 2).reshape(B, Lq, d))


class EncoderLayer(nn.Module):
    def __init__(self, d_model: int, n_heads: int, dim_feedforward: int, dropout: float):
        super().__init__()
        self.self_attn = Attention(d_model, n_heads, dropout)
        self.ffn = FeedForward(d_model, dim_feedforward, dropout)

    def forward(self, src: torch.Tensor, pos: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        qk = src + pos  # (B, HW, d)
        return self.ffn(self.self_attn(src, qk, qk, src, key_padding_mask=mask))


class DecoderLayer(nn.Module):
    def __init__(self, d_model: int, n_heads: int, dim_feedforward: int, dropout: float):
        super().__init__()
        self.self_attn = Attention(d_model, n_heads, dropout)
        self.cross_attn = Attention(d_model, n_heads, dropout)
        self.ffn = FeedForward(d_model, dim_feedforward, dropout)

    def forward(self, tgt: torch.Tensor, memory: torch.Tensor, pos: torch.Tensor, query_pos: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        qk = tgt + query_pos  # (B, N, d)
        tgt = self.self_attn(tgt, qk, qk, tgt)
        tgt = self.cross_attn(tgt, tgt + query_pos, memory + pos, memory, key_padding_mask=mask)
        return self.ffn(tgt)


class Transformer(nn.Module):
    """Encoder-decoder: (B, HW, d) features + (B, HW, d) positions + (N, d) queries -> (L, B, N, d)."""

    def __init__(self, d_model: int = 256, n_heads: int = 8, enc_layers: int = 6, dec_layers: int = 6, dim_feedforward: int = 2048, dropout: float = 0.1):
        super().__init__()
        if d_model % n_heads:
            raise ValueError(f"d_model {d_model} must be divisible by n_heads {n_heads}")
        self.encoder = nn.ModuleList(EncoderLayer(d_model, n_heads, dim_feedforward, dropout) for _ in range(enc_layers))
        self.decoder = nn.ModuleList(DecoderLayer(d_model, n_heads, dim_feedforward, dropout) for _ in range(dec_layers))
        self.decoder_norm = nn.LayerNorm(d_model)
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def forward(self, src: torch.Tensor, pos: torch.Tensor, query_embed: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """``mask`` (B, HW) is True at padded positions, which attention ignores."""
        return self.decode(self.encode(src, pos, mask), pos, query_embed, mask)

    def encode(self, src: torch.Tensor, pos: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """(B, HW, d) tokens + (B, HW, d) positions -> (B, HW, d) encoder memory."""
        memory = src
        for layer in self.encoder:
            memory = layer(memory, pos, mask)  # (B, HW, d)
        return memory

    def decode(self, memory: torch.Tensor, pos: torch.Tensor, query_embed: torch.Tensor,
               mask: torch.Tensor | None = None, tgt: torch.Tensor | None = None) -> torch.Tensor:
        """(B, HW, d) memory + its positions + object queries -> (L, B, N, d) per decoder layer.

        ``query_embed``: (N, d) learned queries shared by the batch, or (B, N, d) per image (query
        selection); ``tgt``: the (B, N, d) decoder input (default zeros, DETR).
        """
        query_pos = query_embed if query_embed.ndim == 3 else query_embed.unsqueeze(0).expand(memory.shape[0], -1, -1)
        if tgt is None:
            tgt = torch.zeros_like(query_pos)
        outputs = []
        for layer in self.decoder:
            tgt = layer(tgt, memory, pos, query_pos, mask)
            outputs.append(self.decoder_norm(tgt))
        return torch.stack(outputs)  # (L, B, N, d)
