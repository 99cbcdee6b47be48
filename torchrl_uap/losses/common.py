"""What the project's own policy losses share: the policy as ``actor_network`` and the action key."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

__all__ = ["PolicyLoss"]


class PolicyLoss(LossModule):
    """Base of the losses that call their policy's own methods (distributions, energies, noise nets).

    The policy is a regular submodule (``actor_network``), so ``loss.eval()`` and
    ``loss.parameters()`` reach it. Subclasses implement ``forward`` and return a TensorDict of
    ``loss_*`` entries plus detached metrics.
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys.

        Attributes:
            action (NestedKey): the demonstrated action (or action sequence). Defaults to ``"action"``.
        """

        action: NestedKey = "action"

    default_keys = _AcceptedKeys

    def __init__(self, policy):
        super().__init__()
        self.actor_network = policy

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # no value estimator: these are supervised losses

    @property
    def in_keys(self):
        return [*self.actor_network.in_keys, self.tensor_keys.action]
