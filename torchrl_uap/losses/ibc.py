"""The IBC loss: InfoNCE of the demonstrated action against uniform negatives (paper eq. 4)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch

from torchrl_uap.losses.common import PolicyLoss
from torchrl_uap.policies.registry import register_loss

__all__ = ["IBCLoss"]


@register_loss("ibc")
class IBCLoss(PolicyLoss):
    """``loss_infonce = −log softmax(−E(o, ·))[a*]`` over ``{a*} ∪ {N uniform negatives}``.

    ``a*`` is the demonstrated action (normalised with the policy's statistics); the
    ``num_negatives`` negatives (default: the policy's ``train_negatives``) are drawn uniformly in
    the normalised box [−1, 1] afresh at every call, so the attack, which maximises this loss on
    perturbed states, works on its expectation over negatives. A constant energy gives
    ``log(N + 1)``. Metrics (detached): ``energy_gap`` — mean negative energy minus positive
    energy; ``rank_accuracy`` — how often the positive has the lowest energy.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_uap.policies import make_policy
        >>> policy = make_policy("ibc", cameras=("agentview",), image_size=32, crop=0, feature_dim=8,
        ...                      num_keypoints=4, hidden=(16, 16))
        >>> loss = IBCLoss(policy, num_negatives=7)
        >>> td = TensorDict({("pixels", "agentview"): torch.rand(4, 3, 32, 32), "state": torch.zeros(4, 9),
        ...                  "action": torch.zeros(4, 7)}, batch_size=[4])
        >>> sorted(loss(td).keys())
        ['energy_gap', 'loss_infonce', 'rank_accuracy']
    """

    out_keys = ["loss_infonce", "energy_gap", "rank_accuracy"]

    def __init__(self, policy, *, num_negatives: int | None = None):
        super().__init__(policy)
        self.num_negatives = int(
            num_negatives if num_negatives is not None else policy.config.train_negatives
        )

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        policy = self.actor_network
        positive = policy.normalize(tensordict.get(self.tensor_keys.action)).reshape(
            -1, 1, policy.config.action_dim
        )
        feats = policy.encode(tensordict.reshape(-1))
        negatives = (
            torch.rand(
                positive.shape[0],
                self.num_negatives,
                positive.shape[-1],
                device=positive.device,
                dtype=positive.dtype,
            )
            * 2
            - 1
        )
        energy = policy.energy(feats, torch.cat([positive, negatives], 1))  # [n, 1 + N], positive first
        target = torch.zeros(energy.shape[0], dtype=torch.long, device=energy.device)
        loss = F.cross_entropy(-energy, target)
        with torch.no_grad():
            gap = (energy[:, 1:].mean(-1) - energy[:, 0]).mean()
            # strictly below every negative (a tie, likelier under bf16 autocast, is not a win)
            accuracy = (energy[:, 0] < energy[:, 1:].min(-1).values).float().mean()
        return TensorDict({"loss_infonce": loss, "energy_gap": gap, "rank_accuracy": accuracy})
