"""Attacks: Algorithm 1 (universal perturbation against any LossModule), its data sources, figures."""

from torchrl_uap.attacks.algorithm1 import accumulate_gradient, craft_uap, policy_labels, total_loss
from torchrl_uap.attacks.data import ClosedLoopAttackData, DatasetAttackData
from torchrl_uap.attacks.figures import save_uap_figure, save_uap_sweep_figure

__all__ = [
    "ClosedLoopAttackData",
    "DatasetAttackData",
    "accumulate_gradient",
    "craft_uap",
    "policy_labels",
    "save_uap_figure",
    "save_uap_sweep_figure",
    "total_loss",
]
