"""The LSTM-GMM loss: negative log-likelihood of the expert action sequence (paper eq. 3)."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch

from torchrl_uap.losses.common import PolicyLoss
from torchrl_uap.policies.registry import register_loss

__all__ = ["LSTMGMMLoss"]


@register_loss("lstm_gmm")
class LSTMGMMLoss(PolicyLoss):
    """``loss_nll = −mean_{b,t} log π(a_{b,t} | o_{b,≤t})`` over windows ``[B, T]``.

    The same module trains the policy and drives the attack (which maximises it on perturbed
    windows). Metrics (detached): ``mode_error`` — L2 distance from the expert action to the mean
    of the most likely mode, and ``entropy_weights`` — entropy of the mixture weights.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_uap.policies import make_policy
        >>> policy = make_policy("lstm_gmm", cameras=("agentview",), image_size=32, crop=0,
        ...                      feature_dim=8, num_keypoints=4, rnn_hidden=16)
        >>> loss = LSTMGMMLoss(policy)
        >>> td = TensorDict({("pixels", "agentview"): torch.rand(2, 10, 3, 32, 32),
        ...                  "state": torch.zeros(2, 10, 9), "action": torch.zeros(2, 10, 7)}, [2, 10])
        >>> sorted(loss(td).keys())
        ['entropy_weights', 'loss_nll', 'mode_error']
    """

    out_keys = ["loss_nll", "mode_error", "entropy_weights"]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        expert = tensordict.get(self.tensor_keys.action)
        dist = self.actor_network.distribution(tensordict)
        nll = -dist.log_prob(expert).mean()
        with torch.no_grad():
            weights = dist.mixture_distribution.probs
            mode_error = (self.actor_network.most_likely_mean(dist) - expert).norm(dim=-1).mean()
            entropy = -(weights * weights.clamp_min(1e-12).log()).sum(-1).mean()
        return TensorDict({"loss_nll": nll, "mode_error": mode_error, "entropy_weights": entropy})
