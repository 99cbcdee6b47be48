"""The Vanilla BC loss: TorchRL's own :class:`~torchrl.objectives.BCLoss` with the MSE of paper eq. (2)."""

from __future__ import annotations

from tensordict.nn import TensorDictParams
from torchrl.objectives import BCLoss as _TorchRLBCLoss

from torchrl_uap.policies.registry import register_loss

__all__ = ["BCLoss"]


@register_loss("bc")
class BCLoss(_TorchRLBCLoss):
    """``loss_bc = mean ‖π(s) − a‖²`` — TorchRL's ``BCLoss`` with ``loss_function="l2"`` as default.

    The same object trains the policy (gradients on its parameters) and drives the attack
    (parameters frozen, gradient on the perturbed images). Keys are TorchRL's: ``set_keys(action=...)``
    renames the target/prediction entry.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_uap.policies import make_policy
        >>> policy = make_policy("bc", cameras=("agentview",), image_size=32, crop=0, feature_dim=8)
        >>> loss = BCLoss(policy)
        >>> td = TensorDict({("pixels", "agentview"): torch.rand(4, 3, 32, 32), "state": torch.zeros(4, 9),
        ...                  "action": torch.zeros(4, 7)}, batch_size=[4])
        >>> out = loss(td)
        >>> sorted(out.keys())
        ['loss_bc']
    """

    # TorchRL's BCLoss annotates the actor's parameters but not their target copy, which its
    # ``convert_to_functional`` checks for (a warning on every construction otherwise).
    target_actor_network_params: TensorDictParams

    def __init__(self, policy, **kwargs):
        kwargs.setdefault("loss_function", "l2")
        super().__init__(policy, **kwargs)
