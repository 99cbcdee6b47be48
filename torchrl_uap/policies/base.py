"""What every learned image policy provides, whatever the algorithm."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_uap.policies.encoders import ObservationEncoder
from torchrl_uap.policies.registry import PolicyConfig

__all__ = ["ImagePolicy"]


class ImagePolicy(TensorDictModuleBase):
    """Base of the learned policies: reads ``("pixels", cam)`` and ``"state"``, writes ``"action"``.

    Subclasses build their heads in ``__init__`` and implement :meth:`forward`. Shared here:
    the observation encoder, the keys, dataset statistics (:meth:`fit_stats`) and
    :meth:`reset` (no-op for stateless policies; recurrent ones clear their memory).
    """

    algorithm: str = ""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = config
        self.image_keys = [("pixels", cam) for cam in config.cameras]
        self.in_keys = [*self.image_keys, "state"]
        self.out_keys = ["action"]
        self.encoder = ObservationEncoder(
            config.cameras,
            backbone=config.encoder,
            crop=config.crop,
            num_kp=config.num_keypoints,
            feature_dim=config.feature_dim,
            state_dim=config.state_dim,
        )

    def encode(self, tensordict: TensorDictBase) -> torch.Tensor:
        return self.encoder([tensordict.get(k) for k in self.image_keys], tensordict.get("state"))

    def fit_stats(self, data: TensorDictBase) -> None:
        """Set normalisation statistics from training data (a TensorDict with ``"state"``, ``"action"``)."""
        state = data["state"].float()
        self.encoder.set_state_stats(state.mean(0), state.std(0))

    def reset(self) -> None:
        """Start a new episode (stateless policies: nothing to do)."""
