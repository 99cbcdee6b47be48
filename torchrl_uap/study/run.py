"""Entry point of the study: ``python -m torchrl_uap.study.run experiment=whitebox task=lift``
(``experiment=train`` first trains the checkpoints it needs, with the profile's recipes).

Resumable (rerun the same command: finished cells are skipped), shareable between workers
(``workers=2`` starts two processes on the same study; so does running the command twice) and
sweepable with Hydra multirun (``-m experiment=whitebox,eps_sweep,transfer``; with the
``hydra-submitit-launcher`` plugin, ``hydra/launcher=submitit_slurm`` sends each job to SLURM).
"""

from __future__ import annotations

import json
import multiprocessing as mp

from omegaconf import DictConfig, OmegaConf

from torchrl_uap import _bootstrap  # noqa: F401
from torchrl_uap.cli import entry_point

__all__ = ["main", "run"]


def _worker(container: dict) -> None:
    import logging
    import sys

    from torchrl_uap.study.runner import run_study

    # a spawned interpreter has no Hydra job logging: its progress records (finished cells, crafted UAPs) go
    # to
    # standard output as the first worker's do, in the format of Hydra's console handler
    logging.basicConfig(
        level=logging.INFO, stream=sys.stdout, format="[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"
    )

    run_study(OmegaConf.create(container))


def run(cfg: DictConfig) -> dict:
    """Run the configured experiment with ``cfg.workers`` processes, then render the task's report."""
    from torchrl_uap.policies.checkpoint import checkpoint_lookup
    from torchrl_uap.study.report import write_report
    from torchrl_uap.study.runner import plan, run_study
    from torchrl_uap.study.training import training_jobs

    training = cfg.experiment.name == "train"
    if training:  # bad configuration: fail here, once, not in every worker
        training_jobs(cfg)
    else:
        plan(cfg)
    workers = int(cfg.workers)
    if workers < 1:
        from torchrl_uap.errors import ConfigError

        raise ConfigError(f"workers must be >= 1, got {workers}.")
    helpers = []
    if workers > 1 and not cfg.get("dry_run"):
        container = OmegaConf.to_container(cfg, resolve=True)
        ctx = mp.get_context("spawn")  # fresh interpreters: torch before any MuJoCo context
        helpers = [ctx.Process(target=_worker, args=(container,)) for _ in range(workers - 1)]
        for p in helpers:
            p.start()
    try:
        summary = run_study(cfg)
    finally:
        for p in helpers:
            p.join()
    bad = [p.exitcode for p in helpers if p.exitcode]
    if bad:
        raise RuntimeError(
            f"{len(bad)} worker(s) failed (exit codes {bad}); rerun the same command to resume."
        )
    if cfg.report and not training:
        summary["report"] = str(
            write_report(
                cfg.root,
                [str(cfg.task)],
                cfg.report_dir,
                policies=checkpoint_lookup(cfg)["runs"],
                earlier=cfg.profile.get("earlier"),
                targets=cfg.profile.get("clean_targets"),
                missed_targets=cfg.profile.get("missed_targets"),
                verdict_changes=cfg.profile.get("verdict_changes"),
            )
        )
    return summary


@entry_point("run")
def main(cfg: DictConfig) -> None:
    print(json.dumps(run(cfg), indent=2))


if __name__ == "__main__":
    main()
