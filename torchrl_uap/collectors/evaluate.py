"""Closed-loop evaluation over an explicit list of seeds, through a TorchRL Collector."""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import Compose, EnvBase, InitTracker, Transform, TransformedEnv

from torchrl_uap.collectors.episodes import iter_episodes
from torchrl_uap.provenance import machine_description
from torchrl_uap.runtime import evaluation_mode
from torchrl_uap.transforms import EpisodeSeeds

__all__ = ["evaluate_episodes", "evaluate_policy", "summarize", "load_frames", "wilson_interval"]

log = logging.getLogger(__name__)


def _frames(episode: TensorDictBase) -> TensorDict:
    """The camera images of an episode as the policy saw them (after any perturbation), uint8 HWC."""
    from torchrl_uap.policies.encoders import to_float_chw

    cams = [k for k in episode.keys(True, True) if isinstance(k, tuple) and k[0] == "pixels"]
    out = TensorDict({}, batch_size=episode.shape[:1])
    for key in cams:
        img = to_float_chw(episode.get(key))
        out.set(key, (img.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 2, 3, 1).contiguous())
    return out


def evaluate_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    seeds: Sequence[int],
    *,
    transforms: Sequence[Transform] = (),
    progress: bool = False,
    desc: str = "episodes",
    keep_frames: int = 0,
    journal: str | Path | None = None,
) -> TensorDict:
    """Run one episode per seed and return per-episode results as a ``[len(seeds)]`` TensorDict.

    The env is wrapped with :class:`~torchrl_uap.transforms.EpisodeSeeds`, an
    :class:`~torchrl.envs.InitTracker` (stateful policies and experts use it to spot episode
    starts) and then ``transforms`` (e.g. a perturbation); a :class:`~torchrl.collectors.Collector`
    yields whole episodes, with the policy called exactly once per control step, under ``no_grad``.
    Episodes end on the env's own done (success or horizon).

    An exception inside an episode (a MuJoCo instability, say) does not end the evaluation: the
    episode is recorded as failed (``failed`` set, the reason under the non-tensor ``errors``,
    ``{seed: message}``), a fresh collector resumes with the next seed, and only when *every*
    episode fails is the error raised (that is a bug, not bad luck).

    With ``journal`` (a directory), each episode is written there the moment it ends, and a later call
    with the same journal and seeds runs only the episodes it lacks: a killed evaluation resumes where
    it stopped. Everything an episode draws is seeded by its own seed (the env, the policy's
    :meth:`~torchrl_uap.policies.ImagePolicy.rollout_generator`, a random perturbation's draw), so a
    resumed evaluation gives the results of an uninterrupted one.

    Result entries: ``seed``, ``success`` (any step successful), ``length`` (steps), ``return``
    (sum of rewards), ``seconds`` (wall time of the episode) and ``failed``. With ``keep_frames=k``
    the images of the first ``k`` episodes that ran (as the policy saw them, uint8 HWC) are kept under the
    non-tensor ``frames`` (a list of ``[T]`` TensorDicts, in seed order) for videos.
    """
    from tqdm import tqdm

    seeds = [int(s) for s in seeds]
    book = _Journal(journal, seeds, keep_frames) if journal is not None else None
    rows, frames = book.load() if book is not None else ([None] * len(seeds), {})
    errors: dict[int, str] = {}
    remaining = [i for i, row in enumerate(rows) if row is None]
    if book is not None and len(remaining) < len(seeds):
        log.info(
            f"{journal}: {len(seeds) - len(remaining)} of {len(seeds)} episodes already run; running the rest"
        )

    def finish(i, row, error=None, kept=None):
        rows[i] = row
        if error is not None:
            errors[seeds[i]] = error
        if kept is not None:
            frames[i] = kept
        if book is not None and error is None:  # a failed episode is run again by a resumed evaluation
            book.write(i, row, kept)
        remaining.remove(i)
        bar.update(1)

    t0 = time.perf_counter()
    with torch.no_grad(), tqdm(total=len(remaining), desc=desc, disable=not progress) as bar:
        while remaining:
            chain = [
                t.clone() for t in transforms
            ]  # a transform has one parent env: fresh ones per collector
            order = [seeds[i] for i in remaining]
            wrapped = TransformedEnv(env, Compose(EpisodeSeeds(order), InitTracker(), *chain))
            try:
                for episode in iter_episodes(wrapped, policy, limit=len(remaining)):
                    now = time.perf_counter()
                    i = remaining[0]
                    seed = int(episode["episode_seed"][0])
                    if seed != seeds[i]:
                        raise RuntimeError(f"episode seed {seed} out of order (expected {seeds[i]}).")
                    row = _row(
                        seed,
                        episode["next", "success"].any(),
                        episode.shape[0],
                        episode["next", "reward"].sum(),
                        now - t0,
                        failed=False,
                    )
                    finish(i, row, kept=_frames(episode) if i < keep_frames else None)
                    t0 = now
            except Exception as err:  # noqa: BLE001 - one bad episode must not lose the others
                i = remaining[0]
                message = f"{type(err).__name__}: {err}"
                finish(i, _row(seeds[i], False, 0, 0.0, time.perf_counter() - t0, failed=True), message)
                t0 = time.perf_counter()
                if all(bool(r["failed"]) for r in rows if r is not None) and not remaining:
                    raise RuntimeError(f"every episode failed; the first: {errors[seeds[0]]}") from err
                log.warning(f"episode seed {seeds[i]} failed and is counted as a failure: {message}")
    results = TensorDict.lazy_stack([TensorDict(r) for r in rows]).contiguous()
    results.set_non_tensor("errors", {str(k): v for k, v in errors.items()})
    if keep_frames:
        results.set_non_tensor("frames", [frames[i] for i in sorted(frames)])
    return results


class _Journal:
    """The finished episodes of one evaluation as they end: ``<i>.json`` (the result row of the ``i``-th seed)
    and ``frames/<i>`` (its images, where kept), each written aside and renamed into place, so a kill leaves
    every episode whole or absent. A failed episode is not kept: a resumed evaluation runs it again."""

    def __init__(self, root: str | Path, seeds: list[int], keep_frames: int):
        self.root, self.seeds, self.keep_frames = Path(root), seeds, keep_frames
        self.root.mkdir(parents=True, exist_ok=True)
        for left in [*self.root.glob("*.tmp"), *self.root.glob("frames/*.tmp")]:  # a killed writer's halves
            shutil.rmtree(left) if left.is_dir() else left.unlink()

    def load(self) -> tuple[list[dict | None], dict[int, TensorDict]]:
        """The rows of the finished episodes (``None`` where one is missing) and their kept images."""
        rows, frames = [None] * len(self.seeds), {}
        for i, seed in enumerate(self.seeds):
            try:
                entry = json.loads((self.root / f"{i}.json").read_text())
            except (OSError, json.JSONDecodeError):
                continue
            if entry.get("seed") != seed or entry.get("failed"):  # not this evaluation's finished episode
                continue
            if i < self.keep_frames:
                try:
                    frames[i] = TensorDict.load_memmap(self.root / "frames" / str(i)).clone()
                except Exception:  # noqa: BLE001 - images lost: the episode is run again
                    continue
            rows[i] = _row(
                seed, entry["success"], entry["length"], entry["return"], entry["seconds"], failed=False
            )
        return rows, frames

    def write(self, i: int, row: dict, kept: TensorDict | None) -> None:
        aside = f".{os.getpid()}.tmp"  # this process's: another's half-written file is never touched
        if kept is not None:
            tmp = self.root / "frames" / f"{i}{aside}"
            shutil.rmtree(tmp, ignore_errors=True)
            kept.memmap(tmp)
            shutil.rmtree(self.root / "frames" / str(i), ignore_errors=True)
            os.replace(tmp, self.root / "frames" / str(i))
        tmp = self.root / f"{i}.json{aside}"
        with open(tmp, "w") as f:
            json.dump({k: v.item() for k, v in row.items()}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.root / f"{i}.json")


def _row(seed, success, length, ret, seconds, *, failed) -> dict:
    return {
        "seed": torch.tensor(seed),
        "success": torch.as_tensor(success, dtype=torch.bool),
        "length": torch.tensor(int(length)),
        "return": torch.as_tensor(ret, dtype=torch.float32),
        "seconds": torch.tensor(seconds, dtype=torch.float64),
        "failed": torch.tensor(failed),
    }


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
    keep_frames: int = 0,
    resume: bool = False,
) -> TensorDict:
    """Evaluate ``policy`` (optionally under ``perturbation``) and store the per-episode results.

    The result TensorDict (the format every experiment uses) has, per episode: ``seed``,
    ``success``, ``length``, ``return``, ``seconds``, ``failed`` and ``eps``; ``attack`` names the
    condition, ``errors`` maps the seeds of failed episodes to their reasons and ``machine`` says where they
    ran (:func:`~torchrl_uap.provenance.machine_description`).
    With ``out`` it is written to disk as a memory-mapped TensorDict the moment it is complete,
    and the images of the first ``keep_frames`` episodes beside it (``out/frames/<seed>``, uint8
    HWC, as the policy saw them: what videos are made from, see :func:`load_frames`).

    With ``resume`` (and ``out``), episodes are kept as they end in ``out/episodes`` (removed once the
    results are written) and an evaluation into the same ``out`` that a kill interrupted runs only those it
    lacks (:func:`evaluate_episodes`). Only for an ``out`` that nothing else is evaluated into: a results
    cell of :func:`~torchrl_uap.rundirs.cached_results`, whose unfinished directory is kept only for the
    same identity.

    >>> import tempfile
    >>> from torchrl_uap.envs import RobosuiteEnv
    >>> from torchrl_uap.policies import make_policy
    >>> env = RobosuiteEnv("lift", image_size=32, horizon=3)
    >>> policy = make_policy("bc", image_size=32)
    >>> res = evaluate_policy(env, policy, [0, 1], out=tempfile.mkdtemp(), resume=True)
    >>> res["seed"].tolist(), res["length"].tolist()
    ([0, 1], [3, 3])
    >>> env.close()
    """
    transforms = (
        [perturbation] if perturbation is not None else []
    )  # evaluate_episodes clones it per collector
    if resume and out is None:
        raise ValueError("evaluate_policy(resume=True) needs out=<the directory it resumes in>.")
    journal = Path(out) / "episodes" if resume else None
    with evaluation_mode(policy):
        results = evaluate_episodes(
            env,
            policy,
            seeds,
            transforms=transforms,
            progress=progress,
            desc=attack,
            keep_frames=keep_frames,
            journal=journal,
        )
    frames = results.get_non_tensor("frames") if keep_frames else []
    if keep_frames:
        del results["frames"]
    # the kept images belong to the first episodes that ran (a failed episode has none)
    failed = results["failed"].tolist()
    shown = [s for i, s in enumerate(results["seed"].tolist()[:keep_frames]) if not failed[i]]
    results["eps"] = torch.full((len(seeds),), float(eps), dtype=torch.float64)
    results.set_non_tensor("attack", attack)
    results.set_non_tensor("machine", machine_description())
    if out is not None:
        results.memmap(Path(out))
        for seed, episode in zip(shown, frames):
            episode.memmap(Path(out) / "frames" / str(seed))
        if journal is not None:
            shutil.rmtree(journal, ignore_errors=True)
    return results


def load_frames(cell: str | Path) -> dict[int, TensorDict]:
    """The episodes' images stored by :func:`evaluate_policy` with ``keep_frames``: ``{seed: [T]
    TensorDict}``."""
    root = Path(cell) / "frames"
    if not root.is_dir():
        return {}
    return {int(p.name): TensorDict.load_memmap(p) for p in sorted(root.iterdir(), key=lambda p: int(p.name))}


def summarize(results: TensorDictBase) -> dict:
    """Success rate and episode statistics of one results TensorDict."""
    success = results["success"].float()
    return {
        "attack": results.get_non_tensor("attack"),
        "eps": float(results["eps"][0]) if results.numel() else 0.0,
        "episodes": int(results.numel()),
        "success": float(success.mean()),
        "mean_length": float(results["length"].float().mean()),
        "failed": int(results["failed"].sum()) if "failed" in results.keys() else 0,
    }


def episode_outcomes(res) -> dict:
    """A results TensorDict's per-episode outcomes for a record, ``{"successes": [0/1…], "seeds": […]}`` in
    the same order (``{}`` without seeds): what pairs two records measured on the same seeds.

    >>> import torch
    >>> from tensordict import TensorDict
    >>> res = TensorDict({"success": torch.tensor([True, False]), "seed": torch.tensor([7, 8])}, [2])
    >>> episode_outcomes(res)
    {'successes': [1, 0], 'seeds': [7, 8]}
    """
    if "seed" not in res.keys():
        return {}
    return {
        "successes": [int(x) for x in res["success"].reshape(-1).tolist()],
        "seeds": [int(x) for x in res["seed"].reshape(-1).tolist()],
    }


def wilson_interval(successes: int, episodes: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (scipy's ``binomtest``): what a table of ``episodes`` test
    episodes can tell.

    >>> [round(x, 2) for x in wilson_interval(45, 50)]
    [0.79, 0.96]
    """
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(episodes)).proportion_ci(confidence, method="wilson")
    return float(ci.low), float(ci.high)
