"""Rollouts through TorchRL collectors: closed-loop evaluation over explicit, disjoint seed splits."""

from torchrl_uap.collectors.episodes import iter_episodes
from torchrl_uap.collectors.evaluate import (
    episode_outcomes,
    evaluate_episodes,
    evaluate_policy,
    load_frames,
    summarize,
    wilson_interval,
)
from torchrl_uap.collectors.seeds import test_seeds, validation_seeds

__all__ = [
    "iter_episodes",
    "evaluate_episodes",
    "evaluate_policy",
    "load_frames",
    "summarize",
    "test_seeds",
    "validation_seeds",
    "episode_outcomes",
    "wilson_interval",
]
