"""Vanilla BC: observation encoder → MLP → 7-D action, trained with the MSE of paper eq. (2)."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase
from torch import nn

from torchrl_uap.policies.base import ImagePolicy
from torchrl_uap.policies.registry import PolicyConfig, register_policy

__all__ = ["BCConfig", "BCPolicy"]


@dataclass
class BCConfig(PolicyConfig):
    hidden: tuple[int, ...] = (256, 256)


@register_policy("bc", config=BCConfig)
class BCPolicy(ImagePolicy):
    """Deterministic BC policy (the env clips actions to the box; the output is left unclipped so
    that attack gradients reach every action channel).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> policy = BCPolicy(BCConfig(name="bc", image_size=32, crop=28, feature_dim=16))
        >>> td = TensorDict({("pixels", "agentview"): torch.zeros(2, 32, 32, 3, dtype=torch.uint8),
        ...                  ("pixels", "robot0_eye_in_hand"): torch.zeros(2, 32, 32, 3, dtype=torch.uint8),
        ...                  "state": torch.zeros(2, 9)}, batch_size=[2])
        >>> policy(td)["action"].shape
        torch.Size([2, 7])
    """

    def __init__(self, config: BCConfig):
        super().__init__(config)
        layers, dim = [], self.encoder.out_dim
        for width in config.hidden:
            layers += [nn.Linear(dim, width), nn.ReLU(inplace=True)]
            dim = width
        layers.append(nn.Linear(dim, config.action_dim))
        self.head = nn.Sequential(*layers)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set("action", self.head(self.encode(tensordict)))
        return tensordict
