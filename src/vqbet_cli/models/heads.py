"""Code heads (one categorical per VQ layer), the offset head, and the focal loss."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli.models.mlp import mlp
from vqbet_cli.models.tokenizer import combination_index


def focal_loss(logits: torch.Tensor, target: torch.Tensor, gamma: float = 2.0) -> torch.Tensor:
    """Mean of -(1 - p_t)^gamma log p_t over rows of logits (N, K) with targets (N,)."""
    # float32 whatever the autocast: the loss of a bf16 forward pass is summed in full precision.
    log_p = F.log_softmax(logits.float(), dim=-1).gather(1, target[:, None]).squeeze(1)
    return (-((1 - log_p.exp()) ** gamma) * log_p).mean()


def head_mlp(features: int, hidden: int, out: int) -> nn.Sequential:
    """A prediction head: two hidden GELU layers of width `hidden`."""
    return mlp([features, hidden, hidden, out])


class CodeHeads(nn.Module):
    """Logits for each VQ layer's code.

    Independent: every layer's logits come from the features alone. Autoregressive: layer l
    also sees the (one-hot) codes of layers < l, so the secondary code can depend on the
    primary one.
    """

    def __init__(
        self, features: int, layers: int, codebook_size: int, hidden: int, autoregressive: bool
    ) -> None:
        super().__init__()
        self.layers, self.codebook_size, self.autoregressive = layers, codebook_size, autoregressive
        extra = codebook_size if autoregressive else 0  # one-hot codes of earlier layers
        self.heads = nn.ModuleList(
            head_mlp(features + layer * extra, hidden, codebook_size) for layer in range(layers)
        )

    def logits(
        self, features: torch.Tensor, codes: torch.Tensor | None = None
    ) -> list[torch.Tensor]:
        """Teacher-forced logits per layer: features (N, F), codes (N, N_q) for the inputs."""
        out = []
        for layer, head in enumerate(self.heads):
            inp = features
            if self.autoregressive and layer:
                inp = torch.cat([features, self._onehot(codes[:, :layer], features)], dim=-1)  # type: ignore[index]
            out.append(head(inp))
        return out

    def sample(
        self,
        features: torch.Tensor,
        temperature: float | torch.Tensor,
        generator: torch.Generator | None = None,
        uniforms: torch.Tensor | None = None,
        allowed: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Codes (N, N_q): drawn at `temperature`, or argmax when it is 0.

        With `uniforms` (N, N_q) in [0, 1), row n's code of layer l is the inverse CDF of its
        distribution at uniforms[n, l]: each row's draw then depends on that row alone, not on
        which other rows share the batch. Otherwise `generator` feeds torch.multinomial.

        `allowed` (K^N_q,) marks the code combinations that may be drawn (flat, layer 0 the
        most significant digit); the others get probability 0 (dead-code masking).
        """
        codes: list[torch.Tensor] = []
        if allowed is not None and not self.autoregressive:
            # Independent layers: all distributions are known up front, so each layer is
            # drawn from its marginal of the masked joint (exactly the masked product).
            layer_logits = [head(features) for head in self.heads]
            layer_probs = [F.softmax(lg / _positive(temperature), dim=-1) for lg in layer_logits]
        for layer, head in enumerate(self.heads):
            inp = features
            if self.autoregressive and layer:
                inp = torch.cat([features, self._onehot(torch.stack(codes, 1), features)], dim=-1)
            if allowed is not None and not self.autoregressive:
                logits = layer_logits[layer]
            else:
                logits = head(inp)
            weights = None
            if allowed is not None:
                later = None if self.autoregressive else layer_probs[layer + 1 :]
                weights = self._completions(allowed, codes, later, logits)
            # A tensor temperature is > 0 by contract: it is how a traced graph receives it.
            if not isinstance(temperature, torch.Tensor) and temperature <= 0:
                if weights is not None:
                    logits = logits.masked_fill(weights <= 0, float("-inf"))
                code = logits.argmax(dim=-1)
            else:
                probs = F.softmax(logits / temperature, dim=-1)
                if weights is not None:
                    masked = probs * weights
                    # A row whose allowed codes all underflowed falls back to them, uniformly.
                    empty = masked.sum(-1, keepdim=True) <= 0
                    masked = torch.where(empty, (weights > 0).to(probs.dtype), masked)
                    probs = masked / masked.sum(-1, keepdim=True)
                if uniforms is not None:
                    below = probs.cumsum(-1) <= uniforms[:, layer, None].to(probs.dtype)
                    code = below.sum(-1).clamp(max=self.codebook_size - 1)
                    if weights is not None:
                        # Rounding can leave the CDF's end below u: take the last allowed
                        # code then, never a masked one.
                        possible = torch.arange(self.codebook_size, device=probs.device)
                        code = torch.minimum(code, ((probs > 0) * possible).amax(-1))
                else:
                    code = torch.multinomial(probs, 1, generator=generator).squeeze(1)
            codes.append(code)
        return torch.stack(codes, dim=1)

    def _onehot(self, codes: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return F.one_hot(codes, self.codebook_size).flatten(1).to(like.dtype)

    def _completions(
        self,
        allowed: torch.Tensor,
        chosen: list[torch.Tensor],
        later: list[torch.Tensor] | None,
        like: torch.Tensor,
    ) -> torch.Tensor:
        """(N, K) weight of each code of the next layer given the codes `chosen` so far:
        the probability that the later layers complete it to an allowed combination (with
        `later`, their distributions), or whether any allowed completion exists (without)."""
        k, layer = self.codebook_size, len(chosen)
        block = allowed.to(like.dtype).reshape(k**layer, k, -1)  # (prefixes, K, completions)
        if chosen:
            prefix = combination_index(torch.stack(chosen, dim=-1), k)
        else:
            prefix = torch.zeros(like.shape[0], dtype=torch.long, device=like.device)
        rows = block[prefix]  # (N, K, completions)
        if later is None:
            return (rows.sum(-1) > 0).to(like.dtype)
        rest = torch.ones(like.shape[0], 1, dtype=like.dtype, device=like.device)
        for probs in later:  # outer products, later layers the less significant digits
            rest = (rest[:, :, None] * probs[:, None, :]).reshape(like.shape[0], -1)
        return torch.bmm(rows, rest[:, :, None]).squeeze(-1)


def _positive(temperature: float | torch.Tensor) -> float | torch.Tensor:
    """The temperature to divide logits by for marginals: argmax (0) uses the plain ones."""
    if isinstance(temperature, torch.Tensor):
        return temperature
    return temperature if temperature > 0 else 1.0


class OffsetHead(nn.Module):
    """A continuous correction of the decoded chunk for every (layer, code); the offsets of
    the chosen codes are summed, so the correction depends on the codes picked."""

    def __init__(
        self, features: int, layers: int, codebook_size: int, flat_action: int, hidden: int
    ) -> None:
        super().__init__()
        self.layers, self.codebook_size, self.flat_action = layers, codebook_size, flat_action
        self.net = head_mlp(features, hidden, layers * codebook_size * flat_action)

    def forward(self, features: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """Offsets (N, n*A) for features (N, F) and chosen codes (N, N_q)."""
        table = self.net(features).view(-1, self.layers, self.codebook_size, self.flat_action)
        index = codes[:, :, None, None].expand(-1, -1, 1, self.flat_action)
        return table.gather(2, index).squeeze(2).sum(dim=1)
