"""Policies: scripted experts (demonstrations) and, later, the learned BC policies."""

from torchrl_uap.policies.experts import EXPERTS, LiftExpert, ScriptedExpert, make_expert

__all__ = ["EXPERTS", "LiftExpert", "ScriptedExpert", "make_expert"]
