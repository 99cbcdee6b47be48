"""Where Algorithm 1's states come from.

* :class:`DatasetAttackData` — the demonstrations (the paper): every epoch is one pass over the
  demo frames, in order, with the dataset's actions as labels.
* :class:`ClosedLoopAttackData` — the states the *attacked* policy actually reaches: every epoch a
  TorchRL :class:`~torchrl.collectors.Collector` rolls the policy out through
  ``TransformedEnv(env, uap)`` under the current δ; the clean images are kept beside the perturbed
  ones, and the scripted expert (stateless in the observation) labels each visited state.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import Compose, EnvBase, InitTracker, RenameTransform, TransformedEnv

from torchrl_uap.collectors.episodes import iter_episodes
from torchrl_uap.transforms import EpisodeSeeds, UAPTransform

__all__ = ["DatasetAttackData", "ClosedLoopAttackData"]


class DatasetAttackData:
    """Batches over demo frames: ``data(epoch)`` yields the whole (optionally truncated) dataset.

    Args:
        data: a TensorDict of frames (e.g. ``RobomimicDataset(...).data``).
        keys: entries the loss needs (images, ``"state"``, ``"action"``, ...); others are not read.
        batch_size: frames per batch.
        max_frames: use only the first ``max_frames`` frames (a quick attack); ``None``: all.
    """

    def __init__(self, data: TensorDictBase, keys: Sequence, *, batch_size: int = 256, max_frames: int | None = None):
        self.data = data.select(*keys)
        self.batch_size = int(batch_size)
        self.n = len(data) if max_frames is None else min(len(data), int(max_frames))

    def __call__(self, epoch: int) -> Iterator[TensorDictBase]:
        for start in range(0, self.n, self.batch_size):
            yield self.data[start : min(self.n, start + self.batch_size)].clone()

    def __len__(self) -> int:
        return self.n


class ClosedLoopAttackData:
    """Attack data from closed-loop rollouts of the attacked policy under the current δ.

    Args:
        env: the base env (a :class:`~torchrl_uap.envs.RobosuiteEnv`); wrapped here.
        policy: the attacked policy.
        uap: the perturbation being crafted (its δ is shared, so each epoch sees the current one).
        expert: the scripted expert labelling visited states (deterministic: no noise).
        seeds: seeds of the rollout episodes; epoch ``e`` uses the ``e``-th block of
            ``episodes_per_epoch`` of them (cycling).
        episodes_per_epoch: rollouts per epoch.
        batch_size: frames per gradient batch.
    """

    def __init__(self, env: EnvBase, policy, uap: UAPTransform, expert, seeds: Sequence[int], *,
                 episodes_per_epoch: int = 5, batch_size: int = 256):
        self.env, self.policy, self.uap, self.expert = env, policy, uap, expert
        self.seeds = [int(s) for s in seeds]
        self.episodes_per_epoch = int(episodes_per_epoch)
        self.batch_size = int(batch_size)
        self.last_rollouts: TensorDictBase | None = None

    def _epoch_seeds(self, epoch: int) -> list[int]:
        k = self.episodes_per_epoch
        return [self.seeds[(epoch * k + i) % len(self.seeds)] for i in range(k)]

    def rollouts(self, epoch: int) -> TensorDictBase:
        """Frames visited by the attacked policy (clean images at the policy keys, expert labels)."""
        uap = self.uap.clone()
        image_keys = list(uap.in_keys) or [("pixels", k) for k in self.env.observation_spec["pixels"].keys()]
        clean_keys = [("clean_pixels", k[1]) for k in image_keys]
        uap.in_keys, uap.out_keys = list(image_keys), list(image_keys)
        wrapped = TransformedEnv(
            self.env,
            Compose(
                EpisodeSeeds(self._epoch_seeds(epoch)),
                InitTracker(),
                RenameTransform(in_keys=image_keys, out_keys=clean_keys, create_copy=True),
                uap,
            ),
        )
        frames = []
        was_training = self.policy.training
        self.policy.eval()
        with torch.no_grad():
            for episode in iter_episodes(wrapped, self.policy, limit=self.episodes_per_epoch):
                frames.append(episode.select(*clean_keys, "state", "object"))
        self.policy.train(was_training)
        data = torch.cat(frames)
        out = TensorDict({"state": data["state"]}, batch_size=data.batch_size)
        for clean, key in zip(clean_keys, image_keys):
            out.set(key, data.get(clean))
        with torch.no_grad():
            labels = self.expert(data.select("state", "object").clone())
        out.set("action", labels.get("action"))
        self.last_rollouts = out
        return out

    def __call__(self, epoch: int) -> Iterator[TensorDictBase]:
        data = self.rollouts(epoch)
        for start in range(0, len(data), self.batch_size):
            yield data[start : start + self.batch_size]
