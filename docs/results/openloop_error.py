"""Open-loop action error of trained policies on held-out demos, by phase of the episode.

    python docs/results/openloop_error.py --task square \
        --policies docs/results/study/archive/square/policies/square_dp_small_cnn_seed0 \
                   docs/results/study/archive/square/policies/square_bc_small_cnn_seed0 \
        [--every 2] [--json out.json]

Each policy is given the demo's own observations (never its own rollouts) at every ``--every``-th frame of
the validation demos (``mask/valid``) and its actions are compared with the expert's: a chunking policy's
executed chunk (steps ``n_obs − 1`` on) against the expert's next ``n_action`` actions, the others' one
action against the expert's. Errors are root-mean-square per action group (position 0–2, rotation 3–5,
gripper 6) and per dimension, in the action space the env takes ([−1, 1] per dimension), in five phases of
each demo (its first fifth of frames, …). A policy that is accurate here and fails in closed loop drifts off
the demos' states; one that is inaccurate in a phase here has not learnt that phase. The expert's own RMS
action per phase (the error of predicting zero) is printed as the scale.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import numpy as np
import torch
from tensordict import TensorDict

import torchrl_uap  # noqa: F401  (torch before any render)
from torchrl_uap.data import default_demo_path, read_demo
from torchrl_uap.policies import load_policy

GROUPS = {"position": slice(0, 3), "rotation": slice(3, 6), "gripper": slice(6, 7)}
PHASES = 5


def windows(demo: TensorDict, frames: list[int], n_obs: int) -> TensorDict:
    """``[len(frames), n_obs]`` observation windows ending at each frame (the first frame repeated before the
    demo starts, as the closed-loop queue does)."""
    idx = torch.tensor([[max(0, t - (n_obs - 1 - k)) for k in range(n_obs)] for t in frames])
    obs = demo.select("pixels", "state")
    return obs[idx.reshape(-1)].reshape(len(frames), n_obs)


def errors(policy, demo: TensorDict, frames: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Squared errors ``[F, k, A]`` of the first ``k`` executed actions and their validity mask ``[F, k]``."""
    actions = demo["action"]
    n = actions.shape[0]
    n_obs = int(getattr(policy.config, "n_obs", 1))
    k = int(getattr(policy.config, "n_action", 1))
    window = windows(demo, frames, n_obs)
    policy.reset()
    generator = torch.Generator().manual_seed(0)
    if hasattr(policy, "predict_chunk"):
        pred = policy.predict_chunk(window, generator)  # [F, k, A]
    else:
        pred = policy.predict(window[:, -1]).unsqueeze(1)  # [F, 1, A]
    target = torch.zeros_like(pred)
    mask = torch.zeros(pred.shape[:2], dtype=torch.bool)
    for i, t in enumerate(frames):
        m = min(k, n - t)
        target[i, :m] = actions[t : t + m]
        mask[i, :m] = True
    return ((pred.clamp(-1, 1) - target) ** 2).numpy(), mask.numpy()


def split_names(f, split: str, limit: int | None = None) -> list[str]:
    """The first ``limit`` demos of ``mask/<split>``, in name order (demo_2 before demo_10)."""
    return sorted((n.decode() for n in f["mask"][split][()]), key=lambda n: (len(n), n))[:limit]


def split_demos(f, names: list[str], policy):
    """``(name, demo)`` for each of ``names``, read with ``policy``'s cameras and image size."""
    for name in names:
        yield (
            name,
            read_demo(
                f["data"][name],
                where=f"data/{name}",
                cameras=policy.config.cameras,
                image_size=(policy.config.image_size,) * 2,
                with_next_pixels=False,
            ),
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--policies", nargs="+", required=True, help="checkpoint directories")
    parser.add_argument("--data", default=None, help="demos (default: the task's 84 px file)")
    parser.add_argument("--every", type=int, default=2, help="every n-th frame of each demo")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    path = Path(args.data) if args.data else default_demo_path(args.task, 84)
    policies = {p: load_policy(p) for p in args.policies}
    first = next(iter(policies.values()))
    sums = {p: np.zeros((PHASES, 7)) for p in policies}
    sums_first = {p: np.zeros((PHASES, 7)) for p in policies}
    counts = {p: np.zeros(PHASES) for p in policies}
    counts_first = {p: np.zeros(PHASES) for p in policies}
    expert, expert_n = np.zeros((PHASES, 7)), np.zeros(PHASES)  # the expert's own RMS action: predicting zero
    with h5py.File(path, "r") as f:
        names = split_names(f, "valid")
        for name, demo in split_demos(f, names, first):
            n = demo.shape[0]
            frames = list(range(0, n, args.every))
            phase = np.minimum((np.array(frames) * PHASES) // n, PHASES - 1)
            for ph in range(PHASES):
                expert[ph] += (demo["action"][frames][phase == ph].numpy() ** 2).sum(0)
                expert_n[ph] += (phase == ph).sum()
            for p, policy in policies.items():
                with torch.no_grad():
                    se, mask = errors(policy, demo, frames)
                for ph in range(PHASES):
                    rows = phase == ph
                    sums[p][ph] += (se[rows] * mask[rows][..., None]).sum((0, 1))
                    counts[p][ph] += mask[rows].sum()
                    sums_first[p][ph] += se[rows, 0].sum(0)
                    counts_first[p][ph] += rows.sum()
            print(f"{name}: {n} frames", flush=True)
    out = {"task": args.task, "data": str(path), "demos": len(names), "every": args.every, "policies": {}}
    rms_expert = np.sqrt(expert / expert_n[:, None])
    out["expert_rms"] = {g: rms_expert[:, s].mean(1).round(4).tolist() for g, s in GROUPS.items()}
    out["expert_rms"]["per_dimension"] = rms_expert.round(4).tolist()
    for p in policies:
        rms = np.sqrt(sums[p] / counts[p][:, None])
        rms_first = np.sqrt(sums_first[p] / counts_first[p][:, None])
        out["policies"][p] = {
            g: {
                "executed": rms[:, s].mean(1).round(4).tolist(),
                "first": rms_first[:, s].mean(1).round(4).tolist(),
            }
            for g, s in GROUPS.items()
        }
        out["policies"][p]["per_dimension"] = rms.round(4).tolist()  # [phase][dimension], executed actions
    print(f"RMS action error on {len(names)} validation demos of {path}, phases 1..{PHASES} of each demo")
    for g in GROUPS:
        print(f"  expert's own RMS action, {g:9s} {out['expert_rms'][g]}")
    for p, groups in out["policies"].items():
        print(p)
        for g in GROUPS:
            v = groups[g]
            print(f"  {g:9s} executed {v['executed']}  first action {v['first']}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
