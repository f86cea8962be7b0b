"""The policy's action distribution: one categorical, or one per head (the Ant: one per joint).

Envs keep the Discrete contract: a family with several heads (sizes n_1 .. n_H) exposes the joint
action as one integer in mixed radix, a = sum_h d_h * (n_{h+1} * ... * n_H), the reference's
`MultiDiscreteToUsual` (roboenvs/joint_pong.py), and the heads as `action_heads`. Rollouts, env
workers and checkpoints therefore see one int64 per step whatever the heads; only the policy's
distribution, the inverse-dynamics head and the dynamics model's action input see the heads.

The heads are independent given the observation: log pi(a|x) = sum_h log pi_h(d_h|x), the entropy
is the sum of the heads' entropies, and the action input is the concatenation of one one-hot per
head (sum n_h wide, not prod n_h). With one head every formula is the single categorical's, to the bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch.nn import functional as F


class ActionHeads:
    def __init__(self, sizes: ActionHeads | int | Sequence[int]):
        given = sizes.sizes if isinstance(sizes, ActionHeads) else sizes
        self.sizes: tuple[int, ...] = (int(given),) if isinstance(given, int) else tuple(int(n) for n in given)
        if not self.sizes or min(self.sizes) < 1:
            raise ValueError(f"action heads {self.sizes}: each needs at least one action")
        # Mixed radix, first head most significant (numpy's unravel_index order).
        self.strides = tuple(math.prod(self.sizes[h + 1 :]) for h in range(len(self.sizes)))

    @property
    def width(self) -> int:
        """Logits of the policy and of the inverse-dynamics head; width of the dynamics' action input."""
        return sum(self.sizes)

    @property
    def n(self) -> int:
        """Joint actions: what the env's Discrete space holds."""
        return math.prod(self.sizes)

    def __repr__(self) -> str:
        return f"ActionHeads{self.sizes}"

    def digits(self, actions: torch.Tensor) -> list[torch.Tensor]:
        if len(self.sizes) == 1:
            return [actions]
        return [torch.div(actions, s, rounding_mode="floor") % n for s, n in zip(self.strides, self.sizes, strict=True)]

    def split(self, logits: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return logits.split(self.sizes, dim=-1)

    def sample(self, logits: torch.Tensor) -> torch.Tensor:
        """Gumbel-max sampling in every head, as the reference's CategoricalPd.sample; joint actions."""
        u = torch.rand_like(logits)
        perturbed = logits - torch.log(-torch.log(u))
        if len(self.sizes) == 1:
            return torch.argmax(perturbed, dim=-1)
        heads = [torch.argmax(p, dim=-1) for p in self.split(perturbed)]
        return sum((d * s for d, s in zip(heads, self.strides, strict=True)), torch.zeros_like(heads[0]))

    def log_prob(self, logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Per-sample log pi(a|x), summed over the heads (the rollout's, every step: no entropy)."""
        parts = [
            F.log_softmax(head, dim=-1).gather(1, d[:, None]).squeeze(1)
            for head, d in zip(self.split(logits), self.digits(actions), strict=True)
        ]
        return parts[0] if len(parts) == 1 else torch.stack(parts).sum(0)

    def log_prob_and_entropy(self, logits: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-sample log pi(a|x) and entropy, each summed over the heads."""
        logp, entropy = [], []
        for head, d in zip(self.split(logits), self.digits(actions), strict=True):
            logp_all = F.log_softmax(head, dim=-1)
            logp.append(logp_all.gather(1, d[:, None]).squeeze(1))
            entropy.append(-(logp_all.exp() * logp_all).sum(-1))
        if len(self.sizes) == 1:
            return logp[0], entropy[0]
        return torch.stack(logp).sum(0), torch.stack(entropy).sum(0)

    def one_hot(self, actions: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        """(B, width): one one-hot per head, side by side."""
        parts = [F.one_hot(d, n) for d, n in zip(self.digits(actions), self.sizes, strict=True)]
        return (parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)).to(dtype)

    def cross_entropy(self, logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Per-sample negative log-likelihood of the actions, summed over the heads (the IDF loss)."""
        losses = [
            F.cross_entropy(head, d, reduction="none")
            for head, d in zip(self.split(logits), self.digits(actions), strict=True)
        ]
        return losses[0] if len(losses) == 1 else torch.stack(losses).sum(0)
