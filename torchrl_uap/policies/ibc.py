"""Implicit BC (Florence et al.): an energy model E(o, a) and a derivative-free optimiser.

Actions are min-max normalised to [−1, 1] with statistics of the training demos (buffers, so
they are saved with the checkpoint); the optimiser and the loss's negatives live in that box.
The energy MLP takes ``[features(o), a]``; its first layer is split into an observation part
(computed once per observation) and an action part (once per candidate) — the same function as
a linear layer on the concatenation, without repeating the observation product for every one of
the hundreds of candidates.

Inference (DFO, as IBC / Diffusion Policy's IBC baseline): draw ``dfo_samples`` actions
uniformly, then ``dfo_iters`` times resample them ∝ softmax(−E), add Gaussian noise whose std
shrinks by ``dfo_shrink`` each iteration and clamp to the box; return the lowest-energy sample
(or one drawn ∝ softmax(−E), ``dfo_select="sample"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import nn

from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.base import ImagePolicy
from torchrl_uap.policies.normalize import MinMaxActions
from torchrl_uap.policies.registry import PolicyConfig, register_policy

__all__ = ["IBCConfig", "IBCPolicy"]


@dataclass
class IBCConfig(PolicyConfig):
    hidden: tuple[int, ...] = (256, 256, 256)
    dropout: float = 0.0
    train_negatives: int = 256  # Diffusion Policy's IBC: 1024
    dfo_samples: int = 1024  # Diffusion Policy's IBC: 1024
    dfo_iters: int = 3
    dfo_sigma: float = 0.33  # initial noise std, in the normalised box
    dfo_shrink: float = 0.5
    dfo_select: str = "best"  # best | sample


@register_policy("ibc", config=IBCConfig)
class IBCPolicy(MinMaxActions, ImagePolicy):
    """Energy-based policy; :meth:`energy` scores candidate actions, :meth:`forward` runs the DFO.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> cfg = IBCConfig(name="ibc", cameras=("agentview",), image_size=32, crop=0, feature_dim=8,
        ...                 num_keypoints=4, hidden=(16, 16), dfo_samples=32)
        >>> policy = IBCPolicy(cfg).eval()
        >>> td = TensorDict({("pixels", "agentview"): torch.zeros(2, 32, 32, 3, dtype=torch.uint8),
        ...                  "state": torch.zeros(2, 9)}, batch_size=[2])
        >>> policy(td)["action"].shape
        torch.Size([2, 7])
        >>> policy.energy(policy.encode(td), torch.zeros(2, 5, 7)).shape
        torch.Size([2, 5])
    """

    def __init__(self, config: IBCConfig):
        super().__init__(config)
        if not config.hidden:
            raise ConfigError("ibc needs at least one hidden layer (policy.hidden=[256,256,256]).")
        if config.dfo_select not in ("best", "sample"):
            raise ConfigError(f"ibc dfo_select must be 'best' or 'sample', got {config.dfo_select!r}.")
        if min(config.train_negatives, config.dfo_samples, config.dfo_iters + 1) < 1:
            raise ConfigError("ibc needs train_negatives >= 1, dfo_samples >= 1 and dfo_iters >= 0.")
        width = config.hidden[0]
        self.obs_in = nn.Linear(self.encoder.out_dim, width)
        self.act_in = nn.Linear(config.action_dim, width, bias=False)
        layers = [nn.ReLU(inplace=True), nn.Dropout(config.dropout)]
        for w in config.hidden[1:]:
            layers += [nn.Linear(width, w), nn.ReLU(inplace=True), nn.Dropout(config.dropout)]
            width = w
        layers.append(nn.Linear(width, 1))
        self.trunk = nn.Sequential(*layers)
        self._init_action_stats()

    # ------------------------------------------------------------------ energy
    def energy(self, features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``E(o, a)`` for features ``[*B, F]`` and normalised candidates ``[*B, N, A]`` → ``[*B, N]``."""
        hidden = self.obs_in(features).unsqueeze(-2) + self.act_in(actions)
        return self.trunk(hidden).squeeze(-1)

    @torch.no_grad()
    def optimize(self, features: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """The DFO: normalised actions ``[n, A]`` (within [−1, 1]) for features ``[n, F]``."""
        cfg = self.config
        n, k, a = features.shape[0], cfg.dfo_samples, cfg.action_dim
        rows = torch.arange(n)[:, None]

        def rand(*shape, normal=False):
            draw = torch.randn if normal else torch.rand
            return draw(*shape, generator=generator).to(features.device, features.dtype)

        samples = rand(n, k, a) * 2 - 1
        sigma = cfg.dfo_sigma
        for _ in range(cfg.dfo_iters):
            probs = (-self.energy(features, samples)).softmax(-1)
            idx = torch.multinomial(probs.cpu(), k, replacement=True, generator=generator).to(features.device)
            samples = (samples[rows, idx] + sigma * rand(n, k, a, normal=True)).clamp(-1, 1)
            sigma *= cfg.dfo_shrink
        energy = self.energy(features, samples)
        if cfg.dfo_select == "best":
            pick = energy.argmin(-1, keepdim=True)
        else:
            pick = torch.multinomial((-energy).softmax(-1).cpu(), 1, generator=generator).to(features.device)
        return samples[rows, pick].squeeze(1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        feats = self.encode(tensordict)
        flat = feats.reshape(-1, feats.shape[-1])
        action = self.unnormalize(self.optimize(flat, self.rollout_generator(tensordict)))
        tensordict.set("action", action.reshape(*tensordict.shape, -1))
        return tensordict
