"""The subgoal model's text encoders: instructions -> (token embeddings, attention mask).

Both are frozen and memoise every sentence they have encoded (an evaluation or a training run
meets a few hundred sentences, thousands of times each).

- :class:`TokenText`: a function giving each sentence's token embeddings (the bundled MiniLM's
  by default, :func:`susie_bench.text_encoder.embed_tokens`), padded or cut to a fixed
  length with a mask.
- :class:`ClipText`: a CLIP tokenizer and text model (InstructPix2Pix's), padded to the
  tokenizer's length without a mask, as Stable Diffusion pipelines do.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

TokenEmbedder = Callable[[Sequence[str]], Sequence[np.ndarray]]


class TextEncoder:
    """``encoder(sentences)`` -> float32 ``(n, L, dim)`` embeddings and a bool ``(n, L)`` mask
    (True: a token to attend to), on the CPU; ``encoder.null()`` is the empty prompt's."""

    dim: int
    length: int

    def __init__(self) -> None:
        self._memo: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    def _encode(self, sentences: list[str]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        raise NotImplementedError

    def __call__(self, sentences: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        if isinstance(sentences, str):
            raise TypeError("a text encoder takes a sequence of sentences, not a single string")
        sentences = list(sentences)
        missing = sorted(set(sentences) - set(self._memo))
        if missing:
            self._memo.update(zip(missing, self._encode(missing)))
        if not sentences:
            return torch.zeros(0, self.length, self.dim), torch.zeros(0, self.length, dtype=torch.bool)
        embeddings, masks = zip(*(self._memo[s] for s in sentences))
        return torch.stack(embeddings), torch.stack(masks)

    def null(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The empty prompt's (L, dim) embedding and (L,) mask: the null text."""
        embedding, mask = self([""])
        return embedding[0], mask[0]


class TokenText(TextEncoder):
    """Token embeddings from ``embed_tokens`` (default: the bundled MiniLM's), padded with
    zeros (masked out) or cut to ``length`` tokens."""

    def __init__(self, length: int, dim: int = 384, embed_tokens: TokenEmbedder | None = None):
        super().__init__()
        self.length, self.dim = length, dim
        self._embed_tokens = embed_tokens

    def _encode(self, sentences: list[str]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        embed_tokens = self._embed_tokens
        if embed_tokens is None:
            # The MiniLM encoder lives with the CALVIN instructions (one cached copy for the
            # policies' sentence embeddings and these); imported only when first needed.
            from susie_bench.text_encoder import embed_tokens
        out = []
        for sentence, tokens in zip(sentences, embed_tokens(sentences)):
            tokens = torch.as_tensor(np.asarray(tokens, dtype=np.float32))
            if tokens.ndim != 2 or tokens.shape[1] != self.dim:
                raise ValueError(f"token embeddings of {sentence!r}: expected (tokens, {self.dim}), got {tuple(tokens.shape)}")
            n = min(len(tokens), self.length)
            embedding = torch.zeros(self.length, self.dim)
            embedding[:n] = tokens[:n]
            mask = torch.zeros(self.length, dtype=torch.bool)
            mask[:n] = True
            out.append((embedding, mask))
        return out


class ClipText(TextEncoder):
    """A CLIP tokenizer and text model (frozen): the last hidden state over the padded tokens."""

    def __init__(self, tokenizer: Any, text_model: torch.nn.Module):
        super().__init__()
        self.tokenizer, self.text_model = tokenizer, text_model.eval().requires_grad_(False)
        self.length = int(tokenizer.model_max_length)
        self.dim = int(text_model.config.hidden_size)

    @torch.no_grad()
    def _encode(self, sentences: list[str]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        ids = self.tokenizer(sentences, padding="max_length", max_length=self.length, truncation=True,
                             return_tensors="pt").input_ids
        device = next(self.text_model.parameters()).device
        states = self.text_model(ids.to(device))[0].float().cpu()
        return [(s, torch.ones(self.length, dtype=torch.bool)) for s in states]
