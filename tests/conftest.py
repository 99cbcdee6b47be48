"""Shared fixtures: real robosuite envs at small sizes (32x32, short horizons), no mocks."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

import torchrl_uap  # noqa: F401  (import order before any render)

SIZE = 32


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)
    yield
    # flush-to-zero is process-wide: a leak breaks later tests (hypothesis refuses to draw floats)
    leaked = torch.tensor([1e-39]).mul(1.0).item() == 0.0
    torch.set_flush_denormal(False)  # only the leaking test fails, not every test after it
    assert not leaked, "this test left subnormal floats flushed to zero (use torchrl_uap.runtime.cpu_math)"


@pytest.fixture(scope="session")
def lift_env():
    from torchrl_uap.envs import RobosuiteEnv

    env = RobosuiteEnv("lift", image_size=SIZE, horizon=120)
    yield env
    env.close()


@pytest.fixture(scope="session")
def lift_parallel():
    """Two Lift envs (horizon 5) in spawned worker processes: started once, as each worker imports torch and
    robosuite afresh (the slowest part of a ParallelEnv). A test that wraps it in a ``TransformedEnv`` must
    not
    close that wrapper: it would close the workers of the tests after it."""
    import functools

    from torchrl.envs import ParallelEnv

    from torchrl_uap.envs import RobosuiteEnv

    env = ParallelEnv(
        2, functools.partial(RobosuiteEnv, "lift", image_size=SIZE, horizon=5), mp_start_method="spawn"
    )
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


#: per-algorithm options that make a policy small enough for unit tests
TINY = {
    "bc": {"hidden": (32,)},
    "lstm_gmm": {"rnn_hidden": 16},
    "ibc": {"hidden": (32, 32), "train_negatives": 15, "dfo_samples": 64},
    "dp": {"down_dims": (16, 32), "step_embed_dim": 8, "inference_steps": 3, "horizon": 8, "n_action": 4},
    "vqbet": {
        "gpt_dim": 16,
        "gpt_layers": 1,
        "gpt_heads": 2,
        "latent_dim": 8,
        "vqvae_hidden": 16,
        "vqvae_steps": 0,
    },
}


def tiny_policy(name="bc", **kwargs):
    """A policy of algorithm ``name`` small enough for unit tests (32x32 images)."""
    from torchrl_uap.policies import make_policy

    kwargs.setdefault("image_size", SIZE)
    kwargs.setdefault("crop", 28)
    kwargs.setdefault("feature_dim", 16)
    kwargs.setdefault("num_keypoints", 8)
    for key, value in TINY[name].items():
        kwargs.setdefault(key, value)
    return make_policy(name, **kwargs)


def image_batch(n=4, size=SIZE, seed=0, window=None):
    """``n`` random frames ``[n]``, or ``n`` windows ``[n, window]``."""
    from torchrl_uap.data.synthetic import random_frames

    if window is None:
        return random_frames(n, size, seed=seed)
    return random_frames(n * window, size, seed=seed).reshape(n, window)


def closed_loop(policy, obs, steps, *, init_at=(0,), seed=None):
    """Call ``policy`` ``steps`` times on copies of one observation, as a rollout would: ``"is_init"``
    at the steps in ``init_at``, ``"episode_seed"`` if given. Returns the actions ``[steps, A]``."""
    out = []
    for t in range(steps):
        td = obs.clone()
        td["is_init"] = torch.tensor([t in init_at])
        if seed is not None:
            td["episode_seed"] = torch.tensor(seed)
        out.append(policy(td)["action"])
    return torch.stack(out)


# ---------------------------------------------------------------- entry points and the study
REPO = Path(__file__).resolve().parents[1]


def commit_all(repo) -> str:
    """``repo`` made a git repository with everything in it committed: the commit's short name."""
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run(git + ["add", "-A"], check=True)
    subprocess.run(git + ["commit", "-qm", "worker"], check=True)
    return subprocess.run(
        git + ["rev-parse", "--short", "HEAD"], check=True, capture_output=True, text=True
    ).stdout.strip()


def run_frozen_script(
    tmp_path, script: str, module: str, body: str, args: list[str], files=(), others: dict | None = None
) -> list[str]:
    """Run ``docs/results/<script>`` (which sources ``frozen.sh``) in a repository of its own whose Python
    ``module`` (a dotted name) says, with ``body.format(which)``, which copy of it ran: the committed one or
    the checkout's, edited after the commit. ``files``: more paths (relative) to create before running;
    ``others``: more modules the script calls, ``{dotted name: code}``, committed as they are. The
    lines the module appended to ``$CALLS``."""
    repo = tmp_path / "repo"
    (repo / "docs" / "results").mkdir(parents=True)
    for name in (script, "frozen.sh"):
        shutil.copy(REPO / "docs" / "results" / name, repo / "docs" / "results")

    def module_file(dotted: str) -> Path:
        parts = dotted.split(".")
        for i in range(1, len(parts)):
            (repo.joinpath(*parts[:i])).mkdir(exist_ok=True)
            (repo.joinpath(*parts[:i]) / "__init__.py").touch()
        return repo.joinpath(*parts[:-1]) / f"{parts[-1]}.py"

    for dotted, text in (others or {}).items():
        module_file(dotted).write_text(text)
    code = module_file(module)
    code.write_text(body.format("committed"))
    commit = commit_all(repo)
    code.write_text(body.format("edited"))
    for path in files:
        (repo / path).parent.mkdir(parents=True, exist_ok=True)
        (repo / path).write_text("{}")
    calls = tmp_path / "calls"
    calls.touch()
    drop = ("PYTHONPATH", "PYTHONSAFEPATH", "CORE", "COMMIT")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    try:
        subprocess.run(
            ["bash", str(repo / "docs" / "results" / script), *args],
            check=True,
            env={**env, "CALLS": str(calls)},
            timeout=120,
            capture_output=True,
            cwd=repo,
        )
    finally:
        shutil.rmtree(f"/tmp/snap-{commit}", ignore_errors=True)
    return calls.read_text().splitlines()


@pytest.fixture(scope="session")
def tiny_demos(tmp_path_factory):
    from torchrl_uap.collect_demos import collect_demos

    out = tmp_path_factory.mktemp("demos") / f"lift_{SIZE}px.hdf5"
    collect_demos("lift", 4, out, image_size=SIZE, horizon=120, seed=5, valid_fraction=0.25, progress=False)
    return out


def compose(config_name: str, overrides: list[str]):
    from torchrl_uap.cli import compose as cli_compose

    return cli_compose(config_name, overrides)


def tiny_policy_overrides(data, run_dir, epochs, policy="bc"):
    sizes = [
        f"policy.{k}={list(v) if isinstance(v, tuple) else v}".replace(" ", "")
        for k, v in TINY[policy].items()
    ]
    return [
        f"policy={policy}",
        f"data={data}",
        f"image_size={SIZE}",
        "policy.crop=28",
        "policy.feature_dim=16",
        "policy.num_keypoints=8",
        *sizes,
        f"epochs={epochs}",
        "eval.every=1",
        "eval.episodes=1",
        "eval.horizon=5",
        "batch_size=16",
        f"run_dir={run_dir}",
        "progress=false",
    ]
