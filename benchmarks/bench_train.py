"""Training throughput: ``train_policy``'s loop against the bare network step on batches already in memory.

    python benchmarks/bench_train.py [--quick] [--data data/demos/lift_84px.hdf5] [--algorithms bc dp vqbet]

For each algorithm (its CPU recipe's batch size, 84 px, both cameras) it times, alternating A B A B …:

* the loop: ``training_batches``' ``sample()`` (replay buffer over the memory-mapped demos, the sampler, the
  window reshape) then ``optimizer_step`` (loss forward, backward, AdamW step, EMA) — exactly what each step
  of ``train_policy`` runs;
* bare: ``optimizer_step`` alone on batches sampled beforehand and held in memory.

VQ-BeT is measured past its VQ-VAE phase (the GPT and image encoders training, most of a run); its first
``vqvae_steps`` steps, which train the action VQ-VAE alone, are printed apart.

It prints samples/s of both and ``P6 <ratio>``, the lowest loop ÷ bare over the algorithms (1.0: the data
pipeline costs nothing). ``--quick``: 3 rounds of 6 steps per algorithm.

    python benchmarks/bench_train.py --precision bf16 [--algorithms bc lstm_gmm ibc dp vqbet]

times instead the bare step in float32 against the same step with ``precision=bf16`` (the loss's forward
under bfloat16 autocast), alternating on the same batches and weights, and prints each side's ms per step
and float32 ÷ bf16.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

import torchrl_uap  # noqa: F401  (import order)

BATCH = {"bc": 64, "lstm_gmm": 16, "ibc": 64, "dp": 16, "vqbet": 16}  # configs/profile/cpu.yaml


def _policy(name: str, image_size: int):
    from torchrl_uap.cli import compose
    from torchrl_uap.policies import make_policy
    from torchrl_uap.training import policy_config_from_cfg

    cfg = compose("train_policy", [f"policy={name}", f"image_size={image_size}"])
    return make_policy(policy_config_from_cfg(cfg))


def _training(name: str, data: Path, phase: int = 2):
    """``(policy, sample, loss module, optimiser)`` of ``name`` at 84 px on ``data``, in train mode; VQ-BeT
    past its VQ-VAE's steps at ``phase`` 2 (the GPT and the encoders train: most of a run)."""
    from torchrl_uap.policies import make_loss
    from torchrl_uap.training import training_batches

    torch.manual_seed(0)
    policy = _policy(name, 84)
    if name == "vqbet" and phase == 2:
        policy.vq_steps.fill_(policy.config.vqvae_steps - 1)
        policy.on_train_step()
    dataset, sample = training_batches(policy, data, BATCH[name])
    policy.fit_stats(dataset.data)
    loss_module = make_loss(policy)
    optimizer = torch.optim.AdamW(loss_module.parameters(), lr=3e-4, weight_decay=1e-6)
    policy.train()
    return policy, sample, loss_module, optimizer


def measure(name: str, data: Path, steps: int, rounds: int, *, phase: int = 2) -> dict:
    from torchrl_uap.training import optimizer_step

    policy, sample, loss_module, optimizer = _training(name, data, phase)
    held = [sample() for _ in range(steps)]  # bare: the same kind of batches, already in memory
    per_batch = held[0].numel()
    optimizer_step(loss_module, optimizer, policy, held[0])  # warm-up (allocations, lazy modules)
    loop, bare = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(steps):
            optimizer_step(loss_module, optimizer, policy, sample())
        loop.append(steps * per_batch / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        for batch in held:
            optimizer_step(loss_module, optimizer, policy, batch)
        bare.append(steps * per_batch / (time.perf_counter() - t0))
    result = {
        "algorithm": name if phase == 2 or name != "vqbet" else "vqbet (VQ-VAE phase)",
        "batch": BATCH[name],
        "window": policy.window,
        "samples_per_step": per_batch,
        "loop_samples_per_s": statistics.median(loop),
        "bare_samples_per_s": statistics.median(bare),
    }
    result["ratio"] = result["loop_samples_per_s"] / result["bare_samples_per_s"]
    return result


def measure_precision(name: str, data: Path, steps: int, rounds: int, precision: str) -> dict:
    """The bare step of ``name`` in float32 against ``precision``, alternating on the same held batches."""
    from torchrl_uap.training import optimizer_step

    policy, sample, loss_module, optimizer = _training(name, data)
    held = [sample() for _ in range(steps)]
    sides = {"float32": None, precision: precision}
    for p in sides.values():  # warm-up of both (oneDNN picks its kernels per dtype)
        optimizer_step(loss_module, optimizer, policy, held[0], precision=p)
    times = {side: [] for side in sides}
    for _ in range(rounds):
        for side, p in sides.items():
            t0 = time.perf_counter()
            for batch in held:
                optimizer_step(loss_module, optimizer, policy, batch, precision=p)
            times[side].append((time.perf_counter() - t0) / steps)
    ms = {side: 1e3 * statistics.median(t) for side, t in times.items()}
    return {
        "algorithm": name,
        "batch": BATCH[name],
        "ms_per_step": ms,
        "ratio": ms["float32"] / ms[precision],
    }


def policy_vq_steps() -> int:
    return _policy("vqbet", 84).config.vqvae_steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--data", default="data/demos/lift_84px.hdf5")
    parser.add_argument("--algorithms", nargs="+", default=["bc", "dp", "vqbet"])
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", default=None)
    parser.add_argument("--precision", default=None, help="time float32 against this (bf16) instead")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.rounds = 6, 3
    data = Path(args.data)
    if not data.exists():
        raise SystemExit(f"error: no demos at {data}: python -m torchrl_uap.collect_demos task=lift n=200")
    from torchrl_uap.provenance import machine_description
    from torchrl_uap.runtime import cpu_math

    results = []
    if args.precision:
        with cpu_math(args.threads):
            for name in args.algorithms:
                r = measure_precision(name, data, args.steps, args.rounds, args.precision)
                results.append(r)
                ms = r["ms_per_step"]
                print(
                    f"{name} (batch {r['batch']}): float32 {ms['float32']:.0f} ms/step, {args.precision} "
                    f"{ms[args.precision]:.0f} ms/step, ratio {r['ratio']:.2f}",
                    flush=True,
                )
        print(machine_description())
        if args.json:
            Path(args.json).write_text(
                json.dumps({"machine": machine_description(), "results": results}, indent=2)
            )
        return
    with cpu_math(args.threads):
        for name in args.algorithms:
            r = measure(name, data, args.steps, args.rounds)
            results.append(r)
            print(
                f"{r['algorithm']}: loop {r['loop_samples_per_s']:.1f} samples/s, "
                f"bare {r['bare_samples_per_s']:.1f} samples/s "
                f"({r['samples_per_step']} samples per step), ratio {r['ratio']:.3f}"
            )
    print(f"P6 {min(r['ratio'] for r in results if r.get('in_p6', True)):.3f}")
    if "vqbet" in args.algorithms:  # its first vqvae_steps train the action VQ-VAE alone: no image is encoded
        with cpu_math(args.threads):
            r = measure("vqbet", data, args.steps, args.rounds, phase=1)
        results.append({**r, "in_p6": False})
        print(
            f"{r['algorithm']}: loop {r['loop_samples_per_s']:.1f} samples/s, bare "
            f"{r['bare_samples_per_s']:.1f} samples/s, ratio {r['ratio']:.3f} (not in P6: the first "
            f"{policy_vq_steps()} steps of a run)"
        )
    print(machine_description())
    if args.json:
        Path(args.json).write_text(
            json.dumps({"machine": machine_description(), "results": results}, indent=2)
        )


if __name__ == "__main__":
    main()
