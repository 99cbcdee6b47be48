"""Attacks: Algorithm 1 (universal perturbation against any LossModule), its data sources, figures, the attack
target (any policy with its loss) and the managed pipeline (craft with snapshots, resume, select on validation
seeds)."""

from torchrl_uap.attacks.algorithm1 import (
    accumulate_gradient,
    craft_uap,
    policy_labels,
    target_labels,
    total_loss,
)
from torchrl_uap.attacks.crafting import check_attack_cfg, craft_selected_uap
from torchrl_uap.attacks.data import ClosedLoopAttackData, DatasetAttackData
from torchrl_uap.attacks.figures import save_episode_video, save_uap_figure, save_uap_sweep_figure
from torchrl_uap.attacks.online import DRAWS, OnlineAttack, pgd
from torchrl_uap.attacks.pipeline import attack_policy, format_table, run_attack
from torchrl_uap.attacks.target import AttackTarget, ImageFormat

__all__ = [
    "DRAWS",
    "AttackTarget",
    "ImageFormat",
    "OnlineAttack",
    "ClosedLoopAttackData",
    "DatasetAttackData",
    "accumulate_gradient",
    "attack_policy",
    "check_attack_cfg",
    "craft_selected_uap",
    "craft_uap",
    "format_table",
    "pgd",
    "policy_labels",
    "run_attack",
    "save_episode_video",
    "save_uap_figure",
    "save_uap_sweep_figure",
    "target_labels",
    "total_loss",
]
