"""Which inputs a trained policy's loss leans on: the loss on demo windows with one input taken away.

    python docs/results/input_reliance.py --task square \
        --policies docs/results/study/archive/square/policies/square_dp_small_cnn_seed0 [...] \
        [--batches 20] [--batch-size 64] [--json out.json]

On ``--batches`` batches of windows of the task's demonstrations (the training sampler's, seeded; ``--split
valid``: of the held-out demos, whose loss beside the training demos' tells under- from overfitting),
each policy's own loss (its evaluation networks: Diffusion Policy's averaged ones, centre crop) is computed on
the true windows and on the same windows with one input changed, every variant with the same random draws
(diffusion steps and noise):

* ``no_history``: the previous observed frame replaced by the current one (images and state), which is what
  the policy sees at an episode's first step (its queue repeats the first frame);
* ``no_state_history`` / ``no_image_history``: the same for the state only / the images only;
* ``images_shuffled``: every frame's images taken from another window of the batch (the state kept);
* ``state_shuffled``: every frame's state taken from another window (the images kept).

Each variant is reported as its loss over the true loss. A policy that reads the scene from its cameras loses
most without them; one that extrapolates the motion it sees in its two frames of proprioception (the
"copycat" shortcut of policies with an observation history) loses most without the history. Policies without
an observation history (``n_obs`` 1, or a single-frame policy) get the shuffles only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

import torchrl_uap  # noqa: F401  (torch before any render)
from torchrl_uap.data import default_demo_path
from torchrl_uap.policies import load_policy, make_loss
from torchrl_uap.training import training_batches


def _pixel_keys(batch) -> list:
    return [k for k in batch.keys(True, True) if isinstance(k, tuple) and k[0] == "pixels"]


def variants(batch, n_obs: int, perm: torch.Tensor) -> dict:
    """The batch with one input changed, by name (the true one first)."""
    pixels = _pixel_keys(batch)
    out = {"true": batch}
    if batch.ndim == 2 and n_obs >= 2:
        for name, keys in (
            ("no_history", [*pixels, "state"]),
            ("no_state_history", ["state"]),
            ("no_image_history", pixels),
        ):
            changed = batch.clone()
            for k in keys:
                value = changed.get(k).clone()
                value[:, : n_obs - 1] = value[:, n_obs - 1 : n_obs]  # every earlier frame := the current one
                changed.set(k, value)
            out[name] = changed
    for name, keys in (("images_shuffled", pixels), ("state_shuffled", ["state"])):
        changed = batch.clone()
        for k in keys:
            changed.set(k, batch.get(k)[perm])
        out[name] = changed
    return out


@torch.no_grad()
def reliance(policy, data: Path, batches: int, batch_size: int, seed: int = 0, split: str = "train") -> dict:
    torch.manual_seed(seed)
    _, sample = training_batches(policy, data, batch_size, filter_key=split)
    loss_module = make_loss(policy)
    policy.eval()
    n_obs = int(getattr(policy.config, "n_obs", 1)) if policy.window > 1 else 1
    sums: dict[str, float] = {}
    for i in range(batches):
        batch = sample()
        perm = torch.randperm(batch.shape[0])
        for name, td in variants(batch, n_obs, perm).items():
            with torch.random.fork_rng():
                torch.manual_seed(seed * 100_003 + i)  # the same draws for every variant of this batch
                loss = sum(v for k, v in loss_module(td).items() if k.startswith("loss_"))
            sums[name] = sums.get(name, 0.0) + float(loss)
    true = sums.pop("true") / batches
    return {"loss": true, "n_obs": n_obs, **{k: (v / batches) / true for k, v in sums.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--policies", nargs="+", required=True, help="run directories (their best/)")
    parser.add_argument("--data", default=None, help="demonstrations (default: the task's 84 px file)")
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--split", default="train", choices=["train", "valid"], help="which demos' windows")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = {}
    for run in args.policies:
        run = Path(run)
        policy = load_policy(run / "best" if (run / "best").is_dir() else run)
        data = Path(args.data) if args.data else default_demo_path(args.task, policy.config.image_size)
        rows[str(run)] = reliance(policy, data, args.batches, args.batch_size, split=args.split)
        print(run, json.dumps({k: round(v, 3) for k, v in rows[str(run)].items()}), flush=True)
    if args.json:
        out = {"task": args.task, "data": str(data), "split": args.split, "rows": rows}
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
