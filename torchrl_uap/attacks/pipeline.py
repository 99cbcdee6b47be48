"""The managed UAP attack on one policy: crafting and selection (:mod:`torchrl_uap.attacks.crafting`), then
clean / uniform noise / UAP success on the test seeds, each a results TensorDict reused while its inputs are
unchanged.

:func:`attack_policy` runs all of it on any policy (an :class:`~torchrl_uap.attacks.AttackTarget`) from
Python;
:func:`run_attack` is what ``train_uap.py`` runs on a checkpoint; :func:`~torchrl_uap.attacks.craft_uap` is
Algorithm 1 itself, for any ``LossModule``.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_uap.attacks.crafting import _weights_digest, check_attack_cfg, craft_selected_uap

__all__ = ["attack_policy", "check_attack_cfg", "craft_selected_uap", "format_table", "run_attack"]

log = logging.getLogger(__name__)


def format_table(rows: list[dict]) -> str:
    """The clean / random / UAP rows of :func:`run_attack` as a markdown table."""
    lines = ["| condition | eps | episodes | success | mean length |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['attack']} | {r['eps'] * 255:.0f}/255 | {r['episodes']} | {r['success']:.2f} | "
            f"{r['mean_length']:.0f} |"
        )
    return "\n".join(lines)


def run_attack(
    cfg: DictConfig, policy, *, checkpoint: Path | None = None, identity: dict | None = None
) -> dict:
    """The whole managed attack of a ``train_uap`` config on ``policy`` (an
    :class:`~torchrl_uap.attacks.AttackTarget` or one of this project's policies) in ``cfg.out_dir``: craft
    and select (:func:`craft_selected_uap`), then clean / random / UAP on ``cfg.eval.episodes`` test seeds,
    each condition a results TensorDict under ``results/``, reused by a rerun while its inputs are unchanged.
    Returns the summary (also ``summary.json`` and ``table.md``).

    ``checkpoint``: the policy's checkpoint directory (its weights are an input of every cell); without one,
    the digest of the policy's weights is. ``identity``: more of what the cells depend on (inference options).
    """
    from torchrl_uap.attacks.target import AttackTarget
    from torchrl_uap.collectors import evaluate_policy, summarize, test_seeds
    from torchrl_uap.envs import RobosuiteEnv, get_task
    from torchrl_uap.rundirs import cached_results, claim_run_dir
    from torchrl_uap.transforms import RandomPerturbation

    task = get_task(cfg.task)
    a = cfg.attack
    eps, alpha = check_attack_cfg(a)
    target = AttackTarget.of(policy)
    size = int(target.image_size or cfg.image_size)
    identity = dict(identity or {})
    if checkpoint is None:  # a policy given from Python: its weights and how it reads its images identify it
        identity["policy_digest"] = _weights_digest(target.module)
        if identity["policy_digest"] is None:
            log.warning(
                f"the policy {target.name!r} is not a torch module: its results cells cannot tell it from "
                "another; give each policy its own out_dir."
            )
        identity["target"] = {
            "image_keys": [list(k) for k in target.image_keys],
            "window": target.window,
            "observed_steps": target.observed_steps,
            "window_padding": list(target.window_padding),
            "image_format": repr(target.image_format),
        }
    out_dir = Path(cfg.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    claim_run_dir(
        out_dir / "config.json",
        OmegaConf.to_container(cfg, resolve=True)
        | {"checkpoint": str(checkpoint) if checkpoint else f"{target.name} {identity['policy_digest']}"},
        resuming=(out_dir / "uap.safetensors").exists(),
        ignore=("progress", "num_threads", "eval", "device"),
        what="a UAP",
    )
    env = RobosuiteEnv(task.name, image_size=size, cameras=target.cameras, horizon=int(cfg.eval.horizon))
    try:
        if isinstance(policy, AttackTarget):  # a policy from elsewhere: one step's worth of checks first
            target.check(env.reset(), int(env.action_spec.shape[-1]))
        uap, timings = craft_selected_uap(
            target,
            env,
            a,
            out_dir,
            task=task.name,
            seed=int(cfg.seed),
            checkpoint=checkpoint,
            progress=bool(cfg.progress),
        )
        seeds = test_seeds(int(cfg.eval.episodes))
        rows = []
        conditions = [("clean", None, 0.0)] if cfg.eval.get("clean", True) else []
        if cfg.eval.random:
            conditions.append(("random", RandomPerturbation(list(uap.in_keys), eps=eps), eps))
        conditions.append(("uap", uap, eps))
        actor = target.actor
        keep = int(cfg.eval.get("keep_frames") or 0)  # images of the first episodes, clean and UAP (videos)
        for name, perturbation, e in conditions:
            t0 = time.perf_counter()
            cell = (
                f"{name}_n{len(seeds)}_h{int(cfg.eval.horizon)}"  # other episode counts/horizons: other cells
            )
            inputs = ([checkpoint / "model.safetensors"] if checkpoint else []) + (
                [out_dir / "uap.safetensors"] if name == "uap" else []
            )
            frames = keep if name != "random" else 0
            res = cached_results(
                out_dir / "results" / cell,
                lambda tmp, p=perturbation, n=name, e=e, k=frames: evaluate_policy(
                    env,
                    actor,
                    seeds,
                    perturbation=p,
                    attack=n,
                    eps=e,
                    out=tmp,
                    resume=True,
                    progress=bool(cfg.progress),
                    keep_frames=k,
                ),
                identity={
                    "attack": name,
                    "eps": e,
                    "seeds": seeds,
                    **identity,
                    **({"keep_frames": frames} if frames else {}),
                },
                inputs=inputs,
            )
            timings[f"{name}_seconds"] = time.perf_counter() - t0
            rows.append(summarize(res))
    finally:
        env.close()
    encoder = getattr(getattr(policy, "config", None), "encoder", None)
    summary = {
        "task": task.name,
        "policy": target.name,
        "checkpoint": str(checkpoint) if checkpoint else None,
        **identity,
        "eps": eps,
        "alpha": alpha,
        "epochs": int(a.epochs),
        "source": a.source,
        "labels": a.labels,
        "attack": OmegaConf.to_container(a, resolve=True),  # every option it was crafted with
        "test_episodes": len(seeds),
        "horizon": int(cfg.eval.horizon),
        "image_size": size,
        "encoder": encoder,
        "selected": uap.metadata,
        "rows": rows,
        "timings": timings,
    }
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    (out_dir / "table.md").write_text(format_table(rows) + "\n")
    return summary


def attack_policy(
    policy, task: str, out_dir: str | Path, overrides: list[str] | tuple[str, ...] = ()
) -> dict:
    """The managed attack of ``train_uap.py`` on any policy, from Python: craft a UAP against ``policy`` (an
    :class:`~torchrl_uap.attacks.AttackTarget`: a TorchRL module and its loss), select it on validation
    seeds, test clean / random / UAP on the test seeds; resumable, every stage stored in ``out_dir``.
    ``overrides``: options of ``configs/train_uap.yaml`` (``attack.eps=0.0314``, ``attack.epochs=5``,
    ``eval.episodes=20``, ...).

    Every option and the policy itself (the keys it reads, its action's shape, its loss's ``loss_*`` entries)
    are checked before anything is crafted. Returns the summary (:func:`run_attack`;
    ``format_table(summary["rows"])``).
    """
    from torchrl_uap.cli import compose
    from torchrl_uap.options import check_attack_options, flag, integer
    from torchrl_uap.runtime import cpu_math

    cfg = compose("train_uap", [f"task={task}", "progress=false", *overrides])
    cfg.out_dir = str(out_dir)  # any path (commas, spaces): not through Hydra's override grammar
    check_attack_options(cfg)
    integer(cfg, "image_size", minimum=8)
    flag(cfg, "progress")
    torch.manual_seed(int(cfg.seed))  # a stochastic policy or loss: the same attack on a rerun
    with cpu_math(int(cfg.get("num_threads", 2))):
        return run_attack(cfg, policy)
