"""Craft a white-box UAP against a trained policy (Algorithm 1), select it on validation seeds,
then report clean vs random-noise vs UAP success on test seeds.

Every stage writes its output as soon as it is done (snapshots, the selected δ, one results
TensorDict per condition) and a rerun of the same command skips what is already there.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_uap.errors import ConfigError
from torchrl_uap.attacks.pipeline import check_attack_cfg, craft_selected_uap
from torchrl_uap.rundirs import cached_results, claim_run_dir, policy_overrides
from torchrl_uap.policies.checkpoint import find_checkpoint
from torchrl_uap.runtime import cpu_math, resolve_device

__all__ = ["train_uap", "resolve_checkpoint", "format_table"]


def resolve_checkpoint(cfg: DictConfig) -> Path:
    """``cfg.checkpoint``, else the train_policy run of this task/policy/seed, else the committed one."""
    return find_checkpoint(cfg.task, cfg.policy.name, cfg.policy.encoder, int(cfg.seed), cfg.checkpoint)


def format_table(rows: list[dict]) -> str:
    lines = ["| condition | eps | episodes | success | mean length |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['attack']} | {r['eps'] * 255:.0f}/255 | {r['episodes']} | {r['success']:.2f} | "
                     f"{r['mean_length']:.0f} |")
    return "\n".join(lines)


def train_uap(cfg: DictConfig) -> dict:
    """Craft (or resume) the UAP of ``cfg`` in ``cfg.out_dir``, then test clean / random / UAP on the test seeds.

    Every option is checked first (:func:`~torchrl_uap.experiments.options.check_train_uap_options`), then the
    checkpoint is loaded: bad input ends in a one-line error before anything is crafted.
    """
    from torchrl_uap.experiments.options import check_train_uap_options

    check_train_uap_options(cfg)
    with cpu_math(cfg.get("num_threads", 2)):
        return _train_uap(cfg)


def _train_uap(cfg: DictConfig) -> dict:
    from torchrl_uap.collectors import evaluate_policy, summarize, test_seeds
    from torchrl_uap.envs import RobosuiteEnv, get_task
    from torchrl_uap.policies import load_policy
    from torchrl_uap.transforms import RandomPerturbation

    task = get_task(cfg.task)
    a = cfg.attack
    eps, alpha = check_attack_cfg(a)
    torch.manual_seed(int(cfg.seed))
    ckpt = resolve_checkpoint(cfg)
    overrides = policy_overrides(cfg.get("policy_overrides"))
    policy = load_policy(ckpt, overrides=overrides, device=resolve_device(cfg.get("device")))
    pcfg = policy.config
    if pcfg.image_size != int(cfg.image_size):
        raise ConfigError(f"checkpoint {ckpt} was trained at {pcfg.image_size}px but image_size={cfg.image_size}.")
    out_dir = Path(cfg.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    claim_run_dir(out_dir / "config.json", OmegaConf.to_container(cfg, resolve=True) | {"checkpoint": str(ckpt)},
                  resuming=(out_dir / "uap.safetensors").exists(), ignore=("progress", "num_threads", "eval", "device"),
                  what="a UAP")
    env = RobosuiteEnv(task.name, image_size=pcfg.image_size, cameras=pcfg.cameras, horizon=int(cfg.eval.horizon))
    uap, timings = craft_selected_uap(policy, env, a, out_dir, task=task.name, seed=int(cfg.seed), checkpoint=ckpt,
                                      progress=bool(cfg.progress))

    # ---------------------------------------------------------------- 3. test: clean / random / UAP
    seeds = test_seeds(int(cfg.eval.episodes))
    rows = []
    conditions = [("clean", None, 0.0)] if cfg.eval.get("clean", True) else []
    if cfg.eval.random:
        conditions.append(("random", RandomPerturbation(list(uap.in_keys), eps=eps), eps))
    conditions.append(("uap", uap, eps))
    for name, perturbation, e in conditions:
        t0 = time.perf_counter()
        cell = f"{name}_n{len(seeds)}_h{int(cfg.eval.horizon)}"  # other episode counts/horizons: other cells
        inputs = [ckpt / "model.safetensors"] + ([out_dir / "uap.safetensors"] if name == "uap" else [])
        res = cached_results(out_dir / "results" / cell, lambda tmp, p=perturbation, n=name, e=e: evaluate_policy(
            env, policy, seeds, perturbation=p, attack=n, eps=e, out=tmp, progress=bool(cfg.progress)),
            identity={"attack": name, "eps": e, "seeds": seeds, "policy_overrides": overrides}, inputs=inputs)
        timings[f"{name}_seconds"] = time.perf_counter() - t0
        rows.append(summarize(res))
    env.close()
    table = format_table(rows)
    summary = {"task": task.name, "policy": pcfg.name, "checkpoint": str(ckpt), "policy_overrides": overrides,
               "eps": eps, "alpha": alpha,
               "epochs": int(a.epochs), "source": a.source, "labels": a.labels, "test_episodes": len(seeds),
               "horizon": int(cfg.eval.horizon), "image_size": pcfg.image_size, "encoder": pcfg.encoder,
               "selected": uap.metadata, "rows": rows, "timings": timings}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    (out_dir / "table.md").write_text(table + "\n")
    return summary
