"""Closed-loop success of one policy with some action dimensions taken from another: which part of its action
makes it fail.

    python docs/results/action_swap.py --task square \
        --base docs/results/study/archive/square/policies/square_dp_small_cnn_seed0 \
        --donor docs/results/study/archive/square/policies/square_bc_small_cnn_seed0 \
        --dims 5 [--episodes 20] [--horizon 400] [--json out.json]

Both policies see every observation (a chunking base keeps its own queue); the env executes the base's
action with dimensions ``--dims`` replaced by the donor's. Validation seeds only. ``--dims`` with no value:
the base as it is.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

import torchrl_uap  # noqa: F401  (torch before any render)
from torchrl_uap.collectors import evaluate_policy, summarize, validation_seeds
from torchrl_uap.envs import RobosuiteEnv
from torchrl_uap.policies import load_policy


class ActionSwap(TensorDictModuleBase):
    """``base``'s action with dimensions ``dims`` from ``donor`` (both called on every step)."""

    def __init__(self, base, donor, dims):
        super().__init__()
        self.base, self.donor, self.dims = base, donor, list(dims)
        self.in_keys = sorted(set(base.in_keys) | set(donor.in_keys), key=str) + ["is_init"]
        self.out_keys = ["action"]

    def reset(self) -> None:
        self.base.reset()
        self.donor.reset()

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        donor = self.donor(tensordict.clone(False))["action"]
        action = self.base(tensordict)["action"].clone()
        if self.dims:
            action[..., self.dims] = donor[..., self.dims]
        tensordict.set("action", action)
        return tensordict


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--base", required=True)
    parser.add_argument("--donor", required=True)
    parser.add_argument("--dims", type=int, nargs="*", default=[])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--horizon", type=int, default=400)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    base, donor = load_policy(args.base), load_policy(args.donor)
    same_images = base.config.image_size == donor.config.image_size
    if tuple(base.config.cameras) != tuple(donor.config.cameras) or not same_images:
        raise SystemExit("--base and --donor must read the same cameras at the same image size.")
    env = RobosuiteEnv(
        args.task, image_size=base.config.image_size, cameras=base.config.cameras, horizon=args.horizon
    )
    policy = ActionSwap(base, donor, args.dims).eval()
    results = evaluate_policy(env, policy, validation_seeds(args.episodes), attack=f"swap{args.dims}")
    env.close()
    row = {**summarize(results), "base": args.base, "donor": args.donor, "dims": args.dims}
    print(json.dumps(row))
    if args.json:
        Path(args.json).write_text(json.dumps(row, indent=2))


if __name__ == "__main__":
    main()
