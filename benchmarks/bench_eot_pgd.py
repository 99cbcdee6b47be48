"""EOT on a checkpoint, side by side: per-step PGD's draws as one batch, with the copies' images encoded once
or each, against one draw at a time; and an EOT UAP gradient (Algorithm 1's inner step) with the encoder
working once for all draws against once per draw.

    python benchmarks/bench_eot_pgd.py [--checkpoint runs/policies/cpu_v2/lift_dp_small_cnn_seed0/best]
                                       [--eot 8] [--steps 2] [--rounds 3] [--batch 16]

``pgd(..., eot=N)`` makes a stochastic loss's N draws (Diffusion Policy's noise and timesteps, IBC's
negatives, VQ-BeT's codes) as one batch of N copies of the attacked window, whose identical images the
encoder encodes once (``shared_encoding``); the other sides are the same batch with every copy encoded, and
the same work one draw at a time (N calls of ``eot=1``). ``accumulate_gradient(..., eot=N)`` of a UAP on a
batch of ``--batch`` windows calls the loss once per draw with the encoder's features of the first reused and
one backward pass; the other side encodes and back-propagates per draw (as for a patch at a random place).
Each round times every side, alternating; the ratios of the medians are printed (one torch thread, images of
the checkpoint's size, random pixels: the cost does not depend on them).
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from unittest import mock

import torch

import torchrl_uap  # noqa: F401
from torchrl_uap.attacks import AttackTarget, accumulate_gradient, pgd
from torchrl_uap.attacks.algorithm1 import _all_modules
from torchrl_uap.data.synthetic import random_frames
from torchrl_uap.policies import load_policy, make_loss
from torchrl_uap.runtime import evaluation_mode
from torchrl_uap.transforms import UAPTransform


class _PerDraw(UAPTransform):
    perturb_draws = True  # as a randomly placed patch: every draw encoded and back-propagated on its own


def _timed(sides: dict, rounds: int) -> dict:
    times = {name: [] for name in sides}
    for fn in sides.values():  # warm-up
        fn()
    for _ in range(rounds):
        for name, fn in sides.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="runs/policies/cpu_v2/lift_dp_small_cnn_seed0/best")
    parser.add_argument("--eot", type=int, default=8)
    parser.add_argument("--steps", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--batch", type=int, default=16, help="windows per batch of the EOT UAP gradient")
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.checkpoint)
    target = AttackTarget.of(policy)
    size = int(policy.config.image_size)
    window = target.window
    cameras = [k[-1] for k in policy.image_keys]
    batch = random_frames(window, size, cameras=cameras, seed=0)
    batch = batch.reshape(1, window) if window > 1 else batch[:1]
    at = [target.observed_steps - 1] if window > 1 else None
    labels = batch.select().clone()
    labels.set("action", target.predict_actions(batch))

    def batched():
        pgd(target, batch, eps=16 / 255, steps=args.steps, eot=args.eot, labels=labels, at=at)

    def each_copy_encoded():
        with mock.patch("torchrl_uap.attacks.online.shared_encoding", lambda *a: contextlib.nullcontext()):
            batched()

    def one_at_a_time():
        for _ in range(args.eot):
            pgd(target, batch, eps=16 / 255, steps=args.steps, eot=1, labels=labels, at=at)

    online = _timed(
        {"batched": batched, "each copy encoded": each_copy_encoded, "one at a time": one_at_a_time},
        args.rounds,
    )
    print(f"{policy.config.name}, window {window}, eot {args.eot}, {args.steps} PGD steps per call")
    for name, m in online.items():
        print(f"  {name}: {m:.3f} s per attacked observation")
    print(f"  speed-up (one at a time / batched): {online['one at a time'] / online['batched']:.2f}")
    print(f"  speed-up (each copy encoded / batched): {online['each copy encoded'] / online['batched']:.2f}")

    loss = make_loss(policy)
    demos = random_frames(args.batch * window, size, cameras=cameras, seed=1)
    demos = demos.reshape(args.batch, window) if window > 1 else demos
    shared = UAPTransform(list(policy.image_keys), eps=16 / 255, image_shape=(3, size, size))
    per_draw = _PerDraw(list(policy.image_keys), eps=16 / 255, image_shape=(3, size, size))
    with evaluation_mode(*_all_modules(loss)):
        offline = _timed(
            {
                "encoder once": lambda: accumulate_gradient(loss, shared, demos, eot=args.eot),
                "encoder per draw": lambda: accumulate_gradient(loss, per_draw, demos, eot=args.eot),
            },
            args.rounds,
        )
    print(f"EOT UAP gradient, {args.batch} windows, eot {args.eot}")
    for name, m in offline.items():
        print(f"  {name}: {m:.3f} s per batch")
    print(f"  speed-up (per draw / once): {offline['encoder per draw'] / offline['encoder once']:.2f}")


if __name__ == "__main__":
    main()
