"""Shared fixtures: real robosuite envs at small sizes (32x32, short horizons), no mocks."""

from __future__ import annotations

import pytest
import torch

import torchrl_uap  # noqa: F401  (import order before any render)

SIZE = 32


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def lift_env():
    from torchrl_uap.envs import RobosuiteEnv

    env = RobosuiteEnv("lift", image_size=SIZE, horizon=120)
    yield env
    env.close()


@pytest.fixture(scope="session")
def lift_episode(lift_env):
    """One successful scripted-expert episode with images (TensorDict ``[T]``)."""
    from torchrl.envs import InitTracker, TransformedEnv

    from torchrl_uap.policies import LiftExpert

    env = TransformedEnv(lift_env, InitTracker())
    env.set_seed(123)
    episode = env.rollout(120, LiftExpert(seed=1), break_when_any_done=True)
    assert bool(episode["next", "success"][-1]), "the expert failed on the fixture seed"
    return episode.exclude("is_init", ("next", "is_init"))


def tiny_policy(**kwargs):
    """A BC policy small enough for unit tests (32x32 images)."""
    from torchrl_uap.policies import make_policy

    kwargs.setdefault("image_size", SIZE)
    kwargs.setdefault("crop", 28)
    kwargs.setdefault("feature_dim", 16)
    kwargs.setdefault("num_keypoints", 8)
    kwargs.setdefault("hidden", (32,))
    return make_policy("bc", **kwargs)


def image_batch(n=4, size=SIZE, seed=0):
    from torchrl_uap.data.synthetic import random_frames

    return random_frames(n, size, seed=seed)
