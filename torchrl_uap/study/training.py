"""The study's ``train`` experiment: every (algorithm, training seed) checkpoint it evaluates, trained
with the profile's recipe for that algorithm.

    python -m torchrl_uap.study.run experiment=train task=lift workers=2

Each job is one :func:`~torchrl_uap.training.train_policy` run into the directory the
study reads checkpoints from (``<policies>/<task>_<algo>_<encoder>_seed<k>``; ``runs/policies`` unless the
profile has a directory of its own, ``profile.policies``). A recipe is a list
of ``train_policy`` overrides under ``profile.train.<algo>`` (epochs, batch size, validation
cadence), followed by the task's own under ``profile.task_train.<task>.<algo>`` where it has some (a setting
taken up after some tasks' runs were trained, e.g. ``[precision=bf16]``: every seed of one task and algorithm
trains alike); the profile adds its encoder, image size, horizon and device. A job is done when its
``summary.json`` reports the recipe's budget (its ``steps``, else its epochs); an unfinished one resumes from
its last epoch, and raising a recipe's budget extends the runs (the learning rate is constant). Workers share
the jobs through ``train_policy``'s own claim on its run directory: a job another process is training is
retried later. With a ``deadline`` (when the machine will stop, taking work in flight with it), a job is
started only if the finished runs of its algorithm say it ends before then (:func:`expected_seconds`).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_uap.cli import compose
from torchrl_uap.errors import ConfigError
from torchrl_uap.rundirs import CellLock
from torchrl_uap.study.cells import CellStore
from torchrl_uap.study.floor import Floor
from torchrl_uap.study.queue import estimate_minutes, limit_reached, max_new, print_dry_run, seconds_left

__all__ = [
    "TrainJob",
    "task_recipe",
    "training_jobs",
    "run_training",
    "expected_seconds",
    "protocol_checkpoint",
]

log = logging.getLogger(__name__)


class TrainJob:
    """One checkpoint of the study: ``train_policy`` with the profile's recipe for ``algo``.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"task": "lift", "num_threads": 1, "progress": False, "profile": {
        ...     "name": "cpu", "encoder": "small_cnn", "image_size": 84, "horizon": 200, "device": "cpu",
        ...     "train": {"bc": ["epochs=60", "eval.every=5"]}}})
        >>> job = TrainJob(cfg, "bc", 1)
        >>> job.name, job.overrides[-2:]
        ('lift_bc_seed1', ['epochs=60', 'eval.every=5'])
        >>> job.overrides[4]
        'run_dir=runs/policies/lift_bc_small_cnn_seed1'
    """

    def __init__(self, cfg: DictConfig, algo: str, seed: int):
        recipes = cfg.profile.get("train") or {}
        recipe = recipes.get(algo)
        if recipe is None:
            raise ConfigError(
                f"profile {cfg.profile.name!r} has no training recipe for {algo!r}: add "
                f"profile.train.{algo} (a list of train_policy overrides, e.g. [epochs=60])."
            )
        self.algo, self.seed, self.name = algo, int(seed), f"{cfg.task}_{algo}_seed{int(seed)}"
        p = cfg.profile
        own = task_recipe(p, str(cfg.task)).get(algo, [])
        from torchrl_uap.policies.checkpoint import checkpoint_lookup

        runs = checkpoint_lookup(cfg)["runs"]  # profile.policies where the profile has its own
        self.overrides = [
            f"task={cfg.task}",
            f"policy={algo}",
            f"seed={int(seed)}",
            f"policy.encoder={p.encoder}",
            f"run_dir={runs / f'{cfg.task}_{algo}_{p.encoder}_seed{int(seed)}'}",
            f"image_size={p.image_size}",
            f"eval.horizon={p.horizon}",
            f"device={p.get('device', 'auto')}",
            f"num_threads={cfg.num_threads}",
            f"progress={str(bool(cfg.progress)).lower()}",
            *[str(o) for o in OmegaConf.to_container(recipe, resolve=True)],
            *own,
        ]

    def config(self) -> DictConfig:
        return compose("train_policy", self.overrides)

    @staticmethod
    def finished(cfg: DictConfig) -> bool:
        """Whether the run has its budget: ``steps`` gradient steps when the recipe gives them, else
        ``epochs``."""
        summary = Path(cfg.run_dir) / "summary.json"
        try:
            done = json.loads(summary.read_text())
            if cfg.get("steps"):
                return done["steps"] >= int(cfg.steps)
            return done["epochs"] >= int(cfg.epochs)
        except (OSError, ValueError, KeyError):
            return False

    @staticmethod
    def changed(cfg: DictConfig) -> list[str]:
        """The settings the run in ``cfg.run_dir`` was trained with that ``cfg`` changes (what a rerun may
        change, :data:`~torchrl_uap.training.RESUMABLE_SETTINGS`, aside): a finished checkpoint of another
        recipe is not this job's."""
        from torchrl_uap.rundirs import changed_settings
        from torchrl_uap.training import RESUMABLE_SETTINGS

        stored = Path(cfg.run_dir) / "train_config.json"
        if not stored.exists():
            return []
        return changed_settings(
            json.loads(stored.read_text()),
            OmegaConf.to_container(cfg, resolve=True),
            ignore=RESUMABLE_SETTINGS,
        )

    @staticmethod
    def status(cfg: DictConfig) -> tuple[str, str]:
        """``("done" | "to run", why)`` for a dry run; ``why`` says where an unfinished run stands."""
        if TrainJob.finished(cfg):
            return "done", ""
        state = Path(cfg.run_dir) / "last" / "state.json"
        budget = f"{cfg.steps} steps" if cfg.get("steps") else f"{cfg.epochs} epochs"
        from torchrl_uap.training import trained_without_state

        if state.exists():
            why = f"epoch {json.loads(state.read_text())['info']['epoch']}, budget {budget}"
        elif trained_without_state(cfg.run_dir):
            why = f"trained short of {budget}, without the training state (last/) to go on from"
        else:
            why = f"new, {budget}"
        if CellLock(Path(cfg.run_dir) / "training").claimed_by_other():
            why += ", being trained by another process"
        return "to run", why


def task_recipe(profile: DictConfig, task: str) -> dict[str, list[str]]:
    """``{algorithm: overrides}`` that ``profile.task_train.<task>`` adds to the recipes of ``task``'s runs
    (empty where it adds none).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> p = OmegaConf.create({"task_train": {"can": {"ibc": ["precision=bf16"]}}})
        >>> task_recipe(p, "can"), task_recipe(p, "lift")
        ({'ibc': ['precision=bf16']}, {})
    """
    node = (profile.get("task_train") or {}).get(task) or {}
    out = {}
    for algo, overrides in node.items():
        if not OmegaConf.is_list(overrides):
            raise ConfigError(
                f"profile.task_train.{task}.{algo} must be a list of train_policy overrides, got "
                f"{overrides!r}: e.g. profile.task_train.{task}.{algo}=[precision=bf16]."
            )
        out[str(algo)] = [str(o) for o in OmegaConf.to_container(overrides, resolve=True)]
    return out


def training_jobs(cfg: DictConfig) -> list[TrainJob]:
    """The study's checkpoints as jobs, algorithm by algorithm (fails early on a missing recipe)."""
    seeds = [int(s) for s in cfg.train_seeds]
    if not seeds:
        raise ConfigError(
            "train_seeds is empty: list the training seeds of the study, e.g. train_seeds=[0,1,2]."
        )
    return [TrainJob(cfg, str(algo), s) for algo in cfg.algorithms for s in seeds]


def protocol_checkpoint(cfg: DictConfig, algo: str, seed: int) -> Path:
    """The checkpoint (``best/``) of the profile's training job ``(algo, seed)`` for ``cfg.task``, once that
    run has finished with the profile's recipe; otherwise a :class:`~torchrl_uap.errors.ConfigError` saying
    why (not trained, being trained, short of the recipe's budget, or trained with other settings). What the
    scripts that attack the protocol's checkpoints one by one (the attack ladder, the defences) check first.

    Examples:
        >>> from torchrl_uap.cli import compose
        >>> cfg = compose("run", ["profile=cpu_v2", "experiment=train", "task=lift",
        ...                       "profile.policies=runs/none"])
        >>> protocol_checkpoint(cfg, "bc", 0)
        Traceback (most recent call last):
        ...
        torchrl_uap.errors.ConfigError: runs/none/lift_bc_small_cnn_seed0 is not trained: ...
    """
    job = TrainJob(cfg, algo, seed)
    job_cfg = job.config()
    run = Path(job_cfg.run_dir)
    train = f"python -m torchrl_uap.study.run profile={cfg.profile.name} experiment=train task={cfg.task}"
    budget = f"{job_cfg.steps} steps" if job_cfg.get("steps") else f"{job_cfg.epochs} epochs"
    if CellLock(run / "training").claimed_by_other():  # a finished run trained further too: best/ may change
        raise ConfigError(f"{run} is being trained (budget {budget}): attack it once it has finished.")
    if changed := TrainJob.changed(job_cfg):
        raise ConfigError(
            f"{run} was trained with other settings ({', '.join(changed)}) than the profile's recipe gives "
            f"(profile.train.{algo}, profile.task_train.{cfg.task}): "
            "attack a checkpoint of the profile's recipe (move this one aside and train it anew)."
        )
    if not TrainJob.finished(job_cfg):
        if not (run / "summary.json").exists() and not (run / "last" / "state.json").exists():
            raise ConfigError(f"{run} is not trained: train it first ({train}).")
        raise ConfigError(f"{run} has not finished its budget of {budget}: train it on ({train}).")
    return run / "best"


def _not_widened(cfg: DictConfig, jobs: list[TrainJob]) -> dict[str, str]:
    """``{job name: why}`` of the unfinished jobs not trained because their algorithm's first seed is below
    the
    study's floor (``widen_below_floor=false``; :meth:`~torchrl_uap.study.floor.Floor.not_widened`):
    judged on the clean cells stored when the run starts."""
    if cfg.get("widen_below_floor", True):
        return {}
    floor = Floor(CellStore(cfg))
    return {
        job.name: why
        for job in jobs
        if not TrainJob.finished(job.config()) and (why := floor.not_widened(job.algo, job.seed)) is not None
    }


def _run_seconds(summary: dict) -> float:
    """Seconds of a run's epochs, validations included (runs recorded before ``val_seconds``: epochs only)."""
    return sum(float(h.get("seconds", 0.0)) + float(h.get("val_seconds", 0.0)) for h in summary["history"])


def expected_seconds(job_cfg: DictConfig, fallback_minutes: float | None = None) -> float | None:
    """Seconds the ``train_policy`` run ``job_cfg`` still needs: the mean time per unit of budget of the
    finished runs of the same task, algorithm and encoder beside it (other seeds) times the units it has left
    — gradient steps where the recipe gives ``steps``, else epochs. With no such run, ``fallback_minutes`` for
    a whole run (the profile's ``train_minutes`` for the task) scaled to the share left, else ``None``
    (nothing to go by)."""
    run_dir = Path(job_cfg.run_dir)
    unit = "step" if job_cfg.get("steps") else "epoch"
    budget = int(job_cfg.steps) if unit == "step" else int(job_cfg.epochs)
    prefix = run_dir.name.rsplit("_seed", 1)[0]
    per_unit = []
    for summary in sorted(run_dir.parent.glob(f"{prefix}_seed*/summary.json")):
        try:
            history = json.loads(summary.read_text())["history"]
            per_unit.append(_run_seconds({"history": history}) / int(history[-1][unit]))
        except (OSError, ValueError, KeyError, IndexError, ZeroDivisionError):
            continue
    state = run_dir / "last" / "state.json"
    done = 0  # units of budget already trained: the last epoch's (its record's step, or the epoch)
    if state.exists():
        info = json.loads(state.read_text())["info"]
        last = (info.get("history") or [{}])[-1]
        done = int(last.get("step", 0)) if unit == "step" else int(info["epoch"])
    left = max(0, budget - done)
    if per_unit:
        return sum(per_unit) / len(per_unit) * left
    return None if fallback_minutes is None else 60.0 * float(fallback_minutes) * left / budget


def run_training(cfg: DictConfig, *, poll_seconds: float = 10.0) -> dict:
    """Train (or resume, or skip) every job of :func:`training_jobs` in this process; a job another process
    is training is retried until it is done (``wait=false``: left to it, listed under ``busy``); one that
    would not end before ``cfg.deadline`` is not started (listed under ``deferred``); with ``cfg.max_new`` it
    returns after that many new checkpoints (``new``)."""
    from torchrl_uap.data.robomimic import require_demos
    from torchrl_uap.training import RunBusyError, demos_path, train_policy

    t0 = time.perf_counter()
    jobs, trained, deferred = training_jobs(cfg), [], []
    seconds_left(cfg.get("deadline"))  # a bad deadline (max_new) fails before anything is trained
    limit = max_new(cfg)
    left_out = _not_widened(cfg, jobs)
    if cfg.get("dry_run"):  # where every job stands, nothing trained
        counts = print_dry_run(
            {
                job.name: ("skipped", left_out[job.name])
                if job.name in left_out
                else TrainJob.status(job.config())
                for job in jobs
            },
            ("done", "to run", "skipped"),
        )
        return {
            "experiment": "train",
            "task": str(cfg.task),
            "jobs": len(jobs),
            "dry_run": counts,
            "trained": [],
            "skipped": left_out,
            "seconds": time.perf_counter() - t0,
        }
    for name, why in left_out.items():
        log.warning(f"skipped {name}: {why}")
    pending = [job for job in jobs if job.name not in left_out]
    for job in pending:  # before anything is trained: the demos every unfinished job trains on
        if not TrainJob.finished(job.config()):
            require_demos(demos_path(job.config()))
    for job in pending:  # before anything is trained: a run of another recipe is not resumed nor kept as done
        if changed := TrainJob.changed(job.config()):
            raise ConfigError(
                f"{job.config().run_dir} was trained with other settings ({', '.join(changed)}) than the "
                f"profile's recipe gives now (profile.train.{job.algo}, profile.task_train.{cfg.task}): "
                f"move it aside to train {job.name} anew with this recipe, or restore the recipe it was "
                "trained with."
            )
    while pending and not limit_reached(limit, trained):
        busy = []
        for job in pending:
            if limit_reached(limit, trained):
                break
            job_cfg = job.config()
            if TrainJob.finished(job_cfg):
                continue
            left = seconds_left(cfg.get("deadline"))
            need = expected_seconds(
                job_cfg,
                estimate_minutes(
                    cfg.profile, "train_minutes", str(cfg.task), job.algo, per_task=not job_cfg.get("steps")
                ),
            )
            if left is not None and need is not None and need > left:
                log.info(
                    f"{job.name}: expected to take {need / 60:.0f} min, {max(left, 0) / 60:.0f} min left "
                    f"before the deadline {cfg.deadline}: not started"
                )
                deferred.append(job.name)
                continue
            log.info(f"{job.name}: train_policy {' '.join(job.overrides)}")
            try:
                summary = train_policy(job_cfg)
            except RunBusyError:
                busy.append(job)
                continue
            trained.append(job.name)
            log.info(json.dumps({"job": job.name, "best_val_success": summary["best_val_success"]}))
        if busy and len(busy) == len(pending):  # the rest is in another worker's hands
            if not cfg.get("wait", True):
                break
            time.sleep(poll_seconds)
        pending = busy
    if limit_reached(limit, trained):
        log.info(f"stopped after max_new={limit} new checkpoints: rerun to go on")
        pending = []
    for job in pending:
        log.info(f"left to another worker: {job.name}")
    return {
        "experiment": "train",
        "task": str(cfg.task),
        "jobs": len(jobs),
        "new": len(trained),
        "trained": trained,
        "skipped": left_out,
        "busy": [job.name for job in pending],
        "deferred": deferred,
        "seconds": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> None:
    """``python -m torchrl_uap.study.training <algorithm> <seed> [overrides of run.yaml]``: the checkpoint of
    :func:`protocol_checkpoint` on stdout, or a one-line error (exit 2) saying why the run is not the
    profile's finished job, e.g. ``python -m torchrl_uap.study.training bc 0 profile=cpu_v2 task=lift``."""
    import argparse

    from torchrl_uap.cli import one_line_errors

    parser = argparse.ArgumentParser(prog="python -m torchrl_uap.study.training", description=main.__doc__)
    parser.add_argument("algorithm")
    parser.add_argument("seed", type=int)
    parser.add_argument("overrides", nargs="*", help="configs/run.yaml overrides: profile=cpu_v2 task=lift")
    args = parser.parse_args(argv)

    @one_line_errors
    def check() -> None:
        from hydra.errors import HydraException
        from omegaconf.errors import OmegaConfBaseException

        from torchrl_uap.policies.registry import store_config_defaults

        store_config_defaults()
        try:  # the run config, then the job's train_policy config: a malformed or unknown override in either
            cfg = compose("run", ["experiment=train", *args.overrides])
            checkpoint = protocol_checkpoint(cfg, args.algorithm, args.seed)
        except ConfigError:  # already says why (a ValueError too)
            raise
        except (HydraException, OmegaConfBaseException, ValueError) as err:
            raise ConfigError(f"{' '.join(args.overrides)}: {str(err).splitlines()[0]}") from None
        print(checkpoint)

    check()


if __name__ == "__main__":
    main()
