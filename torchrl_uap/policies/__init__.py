"""Policies: scripted experts (demonstrations) and learned image policies, registered by name."""

from torchrl_uap.policies.base import ImagePolicy
from torchrl_uap.policies.checkpoint import load_policy, save_policy
from torchrl_uap.policies.experts import EXPERTS, LiftExpert, ScriptedExpert, make_expert
from torchrl_uap.policies.registry import (
    PolicyConfig,
    available_policies,
    make_loss,
    make_policy,
    register_loss,
    register_policy,
)

__all__ = [
    "EXPERTS",
    "ImagePolicy",
    "LiftExpert",
    "PolicyConfig",
    "ScriptedExpert",
    "available_policies",
    "load_policy",
    "make_expert",
    "make_loss",
    "make_policy",
    "register_loss",
    "register_policy",
    "save_policy",
]
