"""Clean success of trained policies over training seeds: the number every table starts from.

    python -m torchrl_uap.experiments.evaluate task=lift policy=lstm_gmm train_seeds=[0,1,2]

Each training seed's best checkpoint is rolled out on the same test seeds; every seed's results
are one memory-mapped TensorDict (``<out_dir>/seed<k>/clean_n<episodes>_h<horizon>``), written
when complete and reused by a rerun. The summary is the mean ± std over training seeds.
"""

from __future__ import annotations

import json
import logging
import statistics
from pathlib import Path

from omegaconf import DictConfig

from torchrl_uap import _bootstrap  # noqa: F401
from torchrl_uap.cli import entry_point
from torchrl_uap.policies.checkpoint import checkpoint_lookup, find_checkpoint
from torchrl_uap.rundirs import cached_results, policy_overrides
from torchrl_uap.runtime import cpu_math, resolve_device

__all__ = ["evaluate_seeds", "main"]

log = logging.getLogger(__name__)


def evaluate_seeds(cfg: DictConfig) -> dict:
    """Clean success of each training seed's checkpoint on the test seeds; every option checked first."""
    from torchrl_uap.options import check_evaluate_options

    check_evaluate_options(cfg)
    with cpu_math(cfg.num_threads):
        return _evaluate_seeds(cfg)


def _evaluate_seeds(cfg: DictConfig) -> dict:
    from torchrl_uap.collectors import evaluate_policy, summarize, test_seeds, validation_seeds
    from torchrl_uap.envs import RobosuiteEnv, get_task
    from torchrl_uap.errors import ConfigError
    from torchrl_uap.policies import load_policy

    task = get_task(cfg.task)
    train_seeds = [int(s) for s in cfg.train_seeds]
    if not train_seeds:
        raise ConfigError(
            "train_seeds is empty: list the training seeds to evaluate, e.g. train_seeds=[0,1,2]."
        )
    if cfg.get("checkpoint") and len(train_seeds) != 1:
        raise ConfigError(
            f"checkpoint={cfg.checkpoint} is one training seed's: give train_seeds=[<its seed>] with it."
        )
    checkpoints = {
        s: find_checkpoint(
            task.name, cfg.policy.name, cfg.policy.encoder, s, cfg.get("checkpoint"), **checkpoint_lookup(cfg)
        )
        for s in train_seeds
    }
    validation = cfg.get("split", "test") == "validation"  # recipe decisions: never on the test seeds
    seeds = validation_seeds(int(cfg.episodes)) if validation else test_seeds(int(cfg.episodes))
    out_dir = Path(cfg.out_dir)
    env, rows = None, []
    overrides = policy_overrides(cfg.get("policy_overrides"))
    device = resolve_device(cfg.get("device"))
    for train_seed, ckpt in checkpoints.items():
        policy = load_policy(ckpt, overrides=overrides, device=device)
        if env is None:
            env = RobosuiteEnv(
                task.name,
                image_size=policy.config.image_size,
                cameras=policy.config.cameras,
                horizon=int(cfg.horizon),
            )
        name = "validation" if validation else "clean"
        cell = out_dir / f"seed{train_seed}" / f"{name}_n{len(seeds)}_h{int(cfg.horizon)}"
        res = cached_results(
            cell,
            lambda tmp, p=policy: evaluate_policy(
                env, p, seeds, attack="clean", out=tmp, resume=True, progress=bool(cfg.progress)
            ),
            identity={"attack": "clean", "seeds": seeds, "policy_overrides": overrides},  # seeds: the split
            inputs=[ckpt / "model.safetensors"],
        )
        row = summarize(res) | {
            "train_seed": train_seed,
            "checkpoint": str(ckpt),
            "val_success": policy.checkpoint_meta.get("val_success"),
            "epoch": policy.checkpoint_meta.get("epoch"),
            "seconds_per_episode": float(res["seconds"].mean()),
            "seconds_per_step": float(res["seconds"].sum() / res["length"].sum().clamp(min=1)),
        }
        rows.append(row)
        log.info(json.dumps(row))
    if env is not None:
        env.close()
    rates = [r["success"] for r in rows]
    summary = {
        "task": task.name,
        "policy": cfg.policy.name,
        "encoder": cfg.policy.encoder,
        "policy_overrides": overrides,
        "split": "validation" if validation else "test",
        "test_episodes": len(seeds),
        "horizon": int(cfg.horizon),
        "rows": rows,
        "mean": statistics.fmean(rates),
        "std": statistics.stdev(rates) if len(rates) > 1 else 0.0,
    }  # sample std
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


@entry_point("evaluate")
def main(cfg: DictConfig) -> None:
    s = evaluate_seeds(cfg)
    print(
        f"{s['task']} / {s['policy']}: clean success {s['mean']:.2f} ± {s['std']:.2f} over training seeds "
        f"{[r['train_seed'] for r in s['rows']]} ({s['test_episodes']} {s['split']} episodes each)"
    )


if __name__ == "__main__":
    main()
