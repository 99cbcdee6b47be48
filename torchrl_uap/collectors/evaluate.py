"""Closed-loop evaluation over an explicit list of seeds, through a TorchRL Collector."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import Compose, EnvBase, InitTracker, Transform, TransformedEnv

from torchrl_uap.collectors.episodes import iter_episodes
from torchrl_uap.transforms import EpisodeSeeds

__all__ = ["evaluate_episodes", "evaluate_policy", "summarize"]


def evaluate_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    seeds: Sequence[int],
    *,
    transforms: Sequence[Transform] = (),
    progress: bool = False,
    desc: str = "episodes",
) -> TensorDict:
    """Run one episode per seed and return per-episode results as a ``[len(seeds)]`` TensorDict.

    The env is wrapped with :class:`~torchrl_uap.transforms.EpisodeSeeds`, an
    :class:`~torchrl.envs.InitTracker` (stateful policies and experts use it to spot episode
    starts) and then ``transforms`` (e.g. a perturbation); a :class:`~torchrl.collectors.Collector`
    yields whole episodes, with the policy called exactly once per control step, under ``no_grad``.
    Episodes end on the env's own done (success or horizon).

    Result entries: ``seed``, ``success`` (any step successful), ``length`` (steps), ``return``
    (sum of rewards) and ``seconds`` (wall time of the episode).
    """
    from tqdm import tqdm

    wrapped = TransformedEnv(env, Compose(EpisodeSeeds(seeds), InitTracker(), *transforms))
    rows = []
    t0 = time.perf_counter()
    with torch.no_grad(), tqdm(total=len(seeds), desc=desc, disable=not progress) as bar:
        for episode in iter_episodes(wrapped, policy, limit=len(seeds)):
            now = time.perf_counter()
            rows.append(
                {
                    "seed": episode["episode_seed"][0],
                    "success": episode["next", "success"].any(),
                    "length": torch.tensor(episode.shape[0]),
                    "return": episode["next", "reward"].sum(),
                    "seconds": torch.tensor(now - t0, dtype=torch.float64),
                }
            )
            t0 = now
            bar.update(1)
    return TensorDict.lazy_stack([TensorDict(r) for r in rows]).contiguous()


def evaluate_policy(
    env: EnvBase,
    policy,
    seeds: Sequence[int],
    *,
    perturbation: Transform | None = None,
    attack: str = "clean",
    eps: float = 0.0,
    out: str | Path | None = None,
    progress: bool = False,
) -> TensorDict:
    """Evaluate ``policy`` (optionally under ``perturbation``) and store the per-episode results.

    The result TensorDict (the format every experiment uses) has, per episode: ``seed``,
    ``success``, ``length``, ``return``, ``seconds`` and ``eps``; ``attack`` names the condition.
    With ``out`` it is written to disk as a memory-mapped TensorDict the moment it is complete.
    """
    transforms = [perturbation.clone()] if perturbation is not None else []
    was_training = getattr(policy, "training", False)
    if hasattr(policy, "eval"):
        policy.eval()
    try:
        results = evaluate_episodes(env, policy, seeds, transforms=transforms, progress=progress, desc=attack)
    finally:
        if was_training:
            policy.train()
    results["eps"] = torch.full((len(seeds),), float(eps), dtype=torch.float64)
    results.set_non_tensor("attack", attack)
    if out is not None:
        results.memmap(Path(out))
    return results


def summarize(results: TensorDictBase) -> dict:
    """Success rate and episode statistics of one results TensorDict."""
    success = results["success"].float()
    return {
        "attack": results.get_non_tensor("attack"),
        "eps": float(results["eps"][0]) if results.numel() else 0.0,
        "episodes": int(results.numel()),
        "success": float(success.mean()),
        "mean_length": float(results["length"].float().mean()),
    }
