"""Min-max action normalisation to [−1, 1] (IBC's box, Diffusion Policy's clipped samples)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

__all__ = ["MinMaxActions"]


class MinMaxActions:
    """Mixin for :class:`~torchrl_uap.policies.ImagePolicy` subclasses that work in a normalised
    action box: buffers ``action_min`` / ``action_max`` (saved with the checkpoint), fitted from
    the training demos in :meth:`fit_stats`.

    Call :meth:`_init_action_stats` in ``__init__`` after the base class.
    """

    def _init_action_stats(self) -> None:
        dim = self.config.action_dim
        self.register_buffer("action_min", -torch.ones(dim))
        self.register_buffer("action_max", torch.ones(dim))

    def fit_stats(self, data: TensorDictBase) -> None:
        super().fit_stats(data)
        action = data["action"].float().reshape(-1, self.config.action_dim)
        low, high = action.min(0).values, action.max(0).values
        pad = ((1e-3 - (high - low)) / 2).clamp_min(0)  # a constant action dim gets a tiny box
        with torch.no_grad():
            self.action_min.copy_(low - pad)
            self.action_max.copy_(high + pad)

    def normalize(self, action: torch.Tensor) -> torch.Tensor:
        return (action - self.action_min) / (self.action_max - self.action_min) * 2 - 1

    def unnormalize(self, action: torch.Tensor) -> torch.Tensor:
        return (action + 1) / 2 * (self.action_max - self.action_min) + self.action_min
