"""Closed-loop evaluation over an explicit list of seeds, through a TorchRL Collector."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, InitTracker, TransformedEnv

from torchrl_uap.transforms import EpisodeSeeds

__all__ = ["evaluate_episodes"]


def evaluate_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    seeds: Sequence[int],
    *,
    init_tracker: bool = True,
    progress: bool = False,
    desc: str = "episodes",
) -> TensorDict:
    """Run one episode per seed and return per-episode results as a ``[len(seeds)]`` TensorDict.

    The env is wrapped with :class:`~torchrl_uap.transforms.EpisodeSeeds` (and an
    :class:`~torchrl.envs.InitTracker`, which stateful policies and experts use to spot episode
    starts); a :class:`~torchrl.collectors.Collector` yields whole episodes, with the policy called
    exactly once per control step. Episodes end on the env's own done (success or horizon).

    Result entries: ``seed``, ``success`` (any step successful), ``length`` (steps), ``return``
    (sum of rewards) and ``seconds`` (wall time of the episode).
    """
    from tqdm import tqdm

    transforms = [EpisodeSeeds(seeds)]
    if init_tracker:
        transforms.append(InitTracker())
    wrapped = TransformedEnv(env, transforms[0])
    for t in transforms[1:]:
        wrapped.append_transform(t)
    collector = Collector(
        wrapped,
        policy,
        frames_per_batch=16,  # polling granularity: whole episodes are yielded
        total_frames=-1,
        trajs_per_batch=1,
        traj_format="padded",
        auto_register_policy_transforms=False,
    )
    rows = []
    t0 = time.perf_counter()
    with tqdm(total=len(seeds), desc=desc, disable=not progress) as bar:
        for batch in collector:
            episode = batch[0][batch[0]["collector", "mask"]]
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
            if len(rows) == len(seeds):
                break
    collector.shutdown(close_env=False)
    results = TensorDict.lazy_stack([TensorDict(r) for r in rows]).contiguous()
    return results
