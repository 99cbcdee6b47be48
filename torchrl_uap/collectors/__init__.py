"""Rollouts through TorchRL collectors: closed-loop evaluation."""

from torchrl_uap.collectors.evaluate import evaluate_episodes

__all__ = ["evaluate_episodes"]
