"""How much of the expert's action a policy's image features carry: probes per action dimension.

    python docs/results/feature_probe.py --task square \
        --policies docs/results/study/archive/square/policies/square_dp_small_cnn_seed0 \
                   docs/results/study/archive/square/policies/square_bc_small_cnn_seed0 \
        [--train-demos 120] [--phase 0.4] [--json out.json]

Each policy's camera features (its evaluation encoder: Diffusion Policy's averaged one; the proprioceptive
part left out) are computed on the frames of the first ``--phase`` of each demo; a ridge regression from them
to the expert's action, and the same through a 2×256 network, are fitted on ``--train-demos`` training demos
and scored (R², per action dimension) on the validation demos (``mask/valid``). A dimension a probe predicts
well from a policy's features is in what its encoder sees; one the policy's own actions miss while a probe
gets it is lost after the encoder.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import numpy as np
import torch
from openloop_error import split_demos, split_names  # beside this script in docs/results/

import torchrl_uap  # noqa: F401  (torch before any render)
from torchrl_uap.data import default_demo_path
from torchrl_uap.policies import load_policy


def image_features(policy, demo) -> torch.Tensor:
    encoder = policy.nets()[0] if hasattr(policy, "nets") else policy.encoder
    images = [demo.get(k) for k in policy.image_keys]
    return torch.cat(encoder.parts(images, demo.get("state"))[:-1], -1)


def frames_of(f, split, n_demos, policies, phase):
    first = next(iter(policies.values()))
    feats = {p: [] for p in policies}
    actions = []
    for _, demo in split_demos(f, split_names(f, split, n_demos), first):
        demo = demo[: max(1, int(phase * demo.shape[0]))]
        actions.append(demo["action"])
        with torch.no_grad():
            for p, policy in policies.items():
                feats[p].append(image_features(policy, demo))
    return {p: torch.cat(v).double().numpy() for p, v in feats.items()}, torch.cat(actions).double().numpy()


def ridge(x_train, y_train, x_test, y_test, alpha=1.0):
    mu, sd = x_train.mean(0), x_train.std(0) + 1e-6
    xt, xs = (x_train - mu) / sd, (x_test - mu) / sd
    xt, xs = np.c_[xt, np.ones(len(xt))], np.c_[xs, np.ones(len(xs))]
    w = np.linalg.solve(xt.T @ xt + alpha * np.eye(xt.shape[1]), xt.T @ y_train)
    pred = xs @ w
    return 1 - ((pred - y_test) ** 2).sum(0) / ((y_test - y_test.mean(0)) ** 2).sum(0)


def mlp(x_train, y_train, x_test, y_test, steps=3000, seed=0):
    """The same probe through a 2×256 ReLU network (Vanilla BC's head), Adam 1e-3, full batch."""
    torch.manual_seed(seed)
    mu, sd = x_train.mean(0), x_train.std(0) + 1e-6
    xt = torch.tensor((x_train - mu) / sd, dtype=torch.float32)
    xs = torch.tensor((x_test - mu) / sd, dtype=torch.float32)
    yt = torch.tensor(y_train, dtype=torch.float32)
    net = torch.nn.Sequential(
        torch.nn.Linear(xt.shape[1], 256),
        torch.nn.ReLU(),
        torch.nn.Linear(256, 256),
        torch.nn.ReLU(),
        torch.nn.Linear(256, yt.shape[1]),
    )
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    for _ in range(steps):
        opt.zero_grad()
        ((net(xt) - yt) ** 2).mean().backward()
        opt.step()
    with torch.no_grad():
        pred = net(xs).double().numpy()
    return 1 - ((pred - y_test) ** 2).sum(0) / ((y_test - y_test.mean(0)) ** 2).sum(0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--policies", nargs="+", required=True)
    parser.add_argument("--data", default=None)
    parser.add_argument("--train-demos", type=int, default=120)
    parser.add_argument("--phase", type=float, default=0.4, help="leading share of each demo's frames")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    path = Path(args.data) if args.data else default_demo_path(args.task, 84)
    policies = {p: load_policy(p) for p in args.policies}
    with h5py.File(path, "r") as f:
        x_train, y_train = frames_of(f, "train", args.train_demos, policies, args.phase)
        x_test, y_test = frames_of(f, "valid", None, policies, args.phase)
    out = {"task": args.task, "phase": args.phase, "train_frames": len(y_train), "test_frames": len(y_test)}
    out["ridge_r2"] = {p: ridge(x_train[p], y_train, x_test[p], y_test).round(3).tolist() for p in policies}
    out["mlp_r2"] = {p: mlp(x_train[p], y_train, x_test[p], y_test).round(3).tolist() for p in policies}
    print(f"R² of probes from image features to each action dimension (first {args.phase:.0%} of each demo;")
    print(f"{len(y_train)} training frames, {len(y_test)} validation frames)")
    for p in policies:
        print(f"  {p}\n    ridge {out['ridge_r2'][p]}\n    MLP   {out['mlp_r2'][p]}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
