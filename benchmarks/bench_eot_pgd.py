"""Per-step PGD with EOT on a checkpoint: the draws as one batch against one draw at a time, side by side.

    python benchmarks/bench_eot_pgd.py [--checkpoint runs/policies/cpu_v2/lift_dp_small_cnn_seed0/best]
                                       [--eot 8] [--steps 2] [--rounds 3]

``pgd(..., eot=N)`` makes a stochastic loss's N draws (Diffusion Policy's noise and timesteps, IBC's
negatives) as one batch of N copies of the attacked window; the other side is the same work one draw at a time
(N calls of ``eot=1``, the loop it replaced). Each round times both, alternating; the ratio of the medians is
printed (one torch thread, images of the checkpoint's size, random pixels: the cost does not depend on them).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

import torchrl_uap  # noqa: F401
from torchrl_uap.attacks import AttackTarget, pgd
from torchrl_uap.data.synthetic import random_frames
from torchrl_uap.policies import load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="runs/policies/cpu_v2/lift_dp_small_cnn_seed0/best")
    parser.add_argument("--eot", type=int, default=8)
    parser.add_argument("--steps", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.checkpoint)
    target = AttackTarget.of(policy)
    size = int(policy.config.image_size)
    window = target.window
    batch = random_frames(window, size, cameras=[k[-1] for k in policy.image_keys], seed=0)
    batch = batch.reshape(1, window) if window > 1 else batch[:1]
    at = [target.observed_steps - 1] if window > 1 else None
    labels = batch.select().clone()
    labels.set("action", target.predict_actions(batch))

    def batched():
        pgd(target, batch, eps=16 / 255, steps=args.steps, eot=args.eot, labels=labels, at=at)

    def one_at_a_time():
        for _ in range(args.eot):
            pgd(target, batch, eps=16 / 255, steps=args.steps, eot=1, labels=labels, at=at)

    times = {"batched": [], "one at a time": []}
    batched()  # warm-up
    for _ in range(args.rounds):
        for name, fn in (("batched", batched), ("one at a time", one_at_a_time)):
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    medians = {k: statistics.median(v) for k, v in times.items()}
    print(f"{policy.config.name}, window {window}, eot {args.eot}, {args.steps} PGD steps per call")
    for name, m in medians.items():
        print(f"  {name}: {m:.3f} s per attacked observation")
    print(f"  speed-up (one at a time / batched): {medians['one at a time'] / medians['batched']:.2f}")


if __name__ == "__main__":
    main()
