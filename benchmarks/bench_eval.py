"""Closed-loop evaluation throughput, measured side by side in one run.

    python benchmarks/bench_eval.py [--quick] [--episodes 8] [--task lift] [--parts] [--skip-p3] [--json F]

* **P2** — steps/s of ``evaluate_policy`` (the Collector path, the committed small-CNN Lift BC policy, both
  84 px cameras) against a bare loop of the same env: robosuite's own ``env.reset()`` / ``env.step()`` plus
  rendering both cameras, no policy, no TorchRL, the same number of episodes of the same lengths. Resets are
  counted in both. Printed as ``P2 <evaluation steps/s ÷ bare steps/s>``.
* **P3** — episodes/s of two evaluation worker processes (each its own env and policy, half the seeds each)
  against one worker doing all of them, both timed from the moment the workers are ready (imports and env
  construction excluded). Printed as ``P3 <two-worker episodes/s ÷ one-worker episodes/s>``.

Each measurement alternates its two sides (A B A B …) so that drift of a noisy machine reaches both; the
ratio is of the medians. ``--quick`` (3 rounds of 4 episodes) finishes in a few minutes on 2 cores.
``--parts`` also times, inside the same episodes, robosuite's ``step``, the rendering and the policy, the rest
being the framework (what bounds P2).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import time

import numpy as np
import torch

import torchrl_uap  # noqa: F401  (import order: torch before the first render)

CHECKPOINT = "checkpoints/lift_bc_small_cnn_seed0"
HORIZON = 200


def _setup(task: str, threads: int):
    from torchrl_uap.envs import RobosuiteEnv
    from torchrl_uap.policies import load_policy

    torch.set_num_threads(threads)
    policy = load_policy(CHECKPOINT)
    env = RobosuiteEnv(
        task, image_size=policy.config.image_size, cameras=policy.config.cameras, horizon=HORIZON
    )
    return env, policy


def evaluation(env, policy, seeds) -> tuple[int, float, list[int]]:
    """``(steps, seconds, lengths)`` of ``evaluate_policy`` on ``seeds``."""
    from torchrl_uap.collectors import evaluate_policy

    t0 = time.perf_counter()
    res = evaluate_policy(env, policy, seeds)
    seconds = time.perf_counter() - t0
    lengths = res["length"].tolist()
    return sum(lengths), seconds, lengths


def bare(env, lengths, seed=0) -> tuple[int, float]:
    """``(steps, seconds)`` of robosuite's own reset/step plus both cameras rendered, for episodes of
    ``lengths``."""
    raw = env.robosuite_env
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    for n in lengths:
        raw.reset()
        env.render_cameras()
        for _ in range(n):
            raw.step(rng.uniform(-1, 1, 7))
            env.render_cameras()
    return sum(lengths), time.perf_counter() - t0


def parts(env, policy, seeds, rounds: int) -> dict:
    """Milliseconds per control step of each part of ``evaluate_policy`` and of the bare loop, timed inside
    the same episodes: robosuite's ``step``, rendering both cameras, the policy's forward pass, and the rest
    (the TorchRL env, transforms, the Collector); then the policy alone on one held observation. Medians of
    ``rounds``."""
    import collections

    spent = collections.defaultdict(float)
    raw = env.robosuite_env
    originals = {}

    def timed(obj, name, key):
        original = getattr(obj, name)
        originals[(obj, name)] = original

        def call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - t0

        setattr(obj, name, call)

    timed(raw, "step", "robosuite step")
    timed(env, "render_cameras", "render")
    timed(policy, "forward", "policy")
    rows = collections.defaultdict(list)
    try:
        for _ in range(rounds):
            for side in ("evaluation", "bare"):
                spent.clear()
                if side == "evaluation":
                    steps, seconds, lengths = evaluation(env, policy, seeds)
                else:
                    steps, seconds = bare(env, lengths)
                known = sum(spent.values())
                for key, value in {**spent, "rest": seconds - known, "total": seconds}.items():
                    rows[side, key].append(1000 * value / steps)
    finally:
        for (obj, name), original in originals.items():
            if name in vars(obj):
                delattr(obj, name)
            else:
                setattr(obj, name, original)
    td = env.reset()
    policy.eval()
    with torch.no_grad():
        for _ in range(5):
            policy(td.clone())
        t0 = time.perf_counter()
        for _ in range(100):
            policy(td.clone())
    alone = (time.perf_counter() - t0) * 10
    return {
        "evaluation": {k: statistics.median(v) for (side, k), v in rows.items() if side == "evaluation"},
        "bare": {k: statistics.median(v) for (side, k), v in rows.items() if side == "bare"},
        "policy_alone_ms": alone,
    }


def _worker(task, seeds, ready, go, out):
    env, policy = _setup(task, threads=1)
    evaluation(env, policy, seeds[:1])  # warm: first calls allocate
    ready.wait()
    go.wait()
    t0 = time.time()
    steps, _, _ = evaluation(env, policy, seeds)
    out.put((t0, time.time(), len(seeds), steps))
    env.close()


def workers(task, seeds, n_workers) -> float:
    """Episodes/s of ``n_workers`` processes splitting ``seeds``, timed from the moment all are ready."""
    ctx = mp.get_context("spawn")
    ready, go, out = ctx.Barrier(n_workers + 1), ctx.Barrier(n_workers + 1), ctx.Queue()
    parts = [seeds[i::n_workers] for i in range(n_workers)]
    procs = [ctx.Process(target=_worker, args=(task, part, ready, go, out)) for part in parts]
    for p in procs:
        p.start()
    ready.wait()
    go.wait()
    results = [out.get() for _ in procs]
    for p in procs:
        p.join()
    start, end = min(r[0] for r in results), max(r[1] for r in results)
    return sum(r[2] for r in results) / (end - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 rounds of 4 episodes (a few minutes)")
    parser.add_argument("--episodes", type=int, default=8, help="episodes per side and round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--task", default="lift")
    parser.add_argument("--skip-p3", action="store_true", help="P2 only (one core is enough)")
    parser.add_argument(
        "--parts", action="store_true", help="also time each part of a step (robosuite, render, policy, rest)"
    )
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.quick:
        args.episodes, args.rounds = 4, 3
    from torchrl_uap.collectors import test_seeds
    from torchrl_uap.provenance import machine_description

    seeds = test_seeds(args.episodes)
    env, policy = _setup(args.task, threads=1)
    evaluation(env, policy, seeds[:1])  # warm-up
    ev, br = [], []
    for _ in range(args.rounds):
        steps, seconds, lengths = evaluation(env, policy, seeds)
        ev.append(steps / seconds)
        steps, seconds = bare(env, lengths)
        br.append(steps / seconds)
    split = parts(env, policy, seeds, args.rounds) if args.parts else None
    env.close()
    result = {
        "machine": machine_description(),
        "task": args.task,
        "episodes": args.episodes,
        "rounds": args.rounds,
        "eval_steps_per_s": statistics.median(ev),
        "bare_steps_per_s": statistics.median(br),
    }
    result["P2"] = result["eval_steps_per_s"] / result["bare_steps_per_s"]
    print(
        f"evaluation {result['eval_steps_per_s']:.1f} steps/s, bare env loop "
        f"{result['bare_steps_per_s']:.1f} steps/s (medians of {args.rounds} rounds of {args.episodes} "
        "episodes)"
    )
    print(f"P2 {result['P2']:.3f}")
    if split is not None:
        result["parts_ms_per_step"] = split
        for side in ("bare", "evaluation"):
            print(f"{side:10s} ms per step: " + ", ".join(f"{k} {v:.2f}" for k, v in split[side].items()))
        print(f"policy alone {split['policy_alone_ms']:.2f} ms per call")
    if not args.skip_p3:
        one, two = [], []
        p3_seeds = test_seeds(2 * args.episodes)
        for _ in range(max(1, args.rounds - 1)):
            one.append(workers(args.task, p3_seeds, 1))
            two.append(workers(args.task, p3_seeds, 2))
        result.update(one_worker_eps=statistics.median(one), two_worker_eps=statistics.median(two))
        result["P3"] = result["two_worker_eps"] / result["one_worker_eps"]
        print(
            f"one worker {result['one_worker_eps']:.3f} episodes/s, two workers "
            f"{result['two_worker_eps']:.3f} episodes/s ({2 * args.episodes} episodes each)"
        )
        print(f"P3 {result['P3']:.3f}")
    print(result["machine"])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
