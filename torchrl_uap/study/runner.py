"""The study: white-box table, ε sweep and grey-/black-box transfer as sets of resumable cells.

A **cell** is one (task, attacker, source seed, target, target seed, ε, episodes, horizon)
evaluation: the target policy rolled out on the test seeds under the attacker's perturbation
(``clean``: none; ``random``: uniform noise; an algorithm's name: the UAP crafted on that
algorithm's ``source_seed`` checkpoint). Each experiment is just the list of cells it needs
(:func:`plan`); cells shared by two experiments are computed once, and a cell of fewer episodes than a stored
one of the same evaluation takes its first episodes
(:meth:`~torchrl_uap.study.cells.CellStore.longer`). Every cell is a memory-mapped
TensorDict under ``<root>/<task>/cells/<name>``, published only when complete and keyed by the
digests of its checkpoint and perturbation, so a rerun skips finished cells and redoes missing,
stale or corrupt ones; a kill loses at most the cell in flight. Perturbations live under
``<root>/<task>/uaps/`` (Algorithm 1, selected on validation seeds) and are crafted on first need.

Several workers (``workers=N``, or the same command started twice) share a study through
per-cell claims (:class:`~torchrl_uap.rundirs.CellLock`). Each experiment writes a
manifest (``<root>/<task>/manifests/<experiment>.json``) of the cells it consists of: reports are
rendered from the manifests and the stored cells alone (:mod:`torchrl_uap.study.report`).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Sequence
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_uap.errors import ConfigError
from torchrl_uap.rundirs import CellLock, cached_results, claim_run_dir, policy_overrides
from torchrl_uap.runtime import cpu_math, resolve_device
from torchrl_uap.study.cells import Cell, CellStore, uap_dir
from torchrl_uap.study.floor import Floor, min_clean_success
from torchrl_uap.study.queue import estimate_minutes, limit_reached, max_new, print_dry_run, seconds_left

__all__ = ["Cell", "plan", "run_study", "uap_dir", "uap_seconds", "EXPERIMENTS"]

log = logging.getLogger(__name__)

EXPERIMENTS = ("train", "whitebox", "eps_sweep", "transfer")


def _seeds(values) -> list[int]:
    seeds = [int(s) for s in values]
    if not seeds:
        raise ConfigError(
            "train_seeds is empty: list the training seeds of the study, e.g. train_seeds=[0,1,2]."
        )
    return seeds


def plan(cfg: DictConfig) -> list[Cell]:
    """The cells of ``cfg.experiment`` for ``cfg.task``, in the order they are run.

    * ``whitebox`` (Table I): per algorithm and training seed, clean, random noise and its own UAP.
    * ``eps_sweep`` (Fig. 2): per algorithm and sweep seed, its own UAP at every ε (ε = 0: clean).
    * ``transfer`` (Table II): rows ``random`` and every attacker algorithm, columns every target;
      same algorithm = grey-box (UAP of seed i on every seed j ≠ i), other algorithms = black-box
      (UAP of every source seed on every target seed).
    * ``train`` has no cells: it trains the checkpoints (:mod:`~torchrl_uap.study.training`).
    """
    exp = cfg.experiment
    if exp.name == "train":
        return []
    task, h = str(cfg.task), int(cfg.profile.horizon)
    algos = [str(a) for a in cfg.algorithms]
    seeds = _seeds(cfg.train_seeds)
    n = int(exp.episodes)
    cells: list[Cell] = []
    if exp.name == "whitebox":
        e = float(exp.eps255)
        for algo in algos:
            for s in seeds:
                cells.append(Cell(task, "clean", None, algo, s, 0, n, h))
                if exp.random:
                    cells.append(Cell(task, "random", None, algo, s, e, n, h))
                cells.append(Cell(task, algo, s, algo, s, e, n, h))
    elif exp.name == "eps_sweep":
        sweep_seeds = _seeds(exp.train_seeds) if exp.get("train_seeds") else seeds
        for algo in algos:
            for s in sweep_seeds:
                for e in (float(v) for v in exp.eps255):
                    cells.append(
                        Cell(task, "clean", None, algo, s, 0, n, h)
                        if e == 0
                        else Cell(task, algo, s, algo, s, e, n, h)
                    )
    elif exp.name == "transfer":
        e = float(exp.eps255)
        attackers = [str(a) for a in exp.attackers] if exp.get("attackers") else ["random", *algos]
        sources = _seeds(exp.source_seeds) if exp.get("source_seeds") else seeds
        for attacker in attackers:
            for target in algos:
                for j in seeds:
                    if attacker == "random":
                        cells.append(Cell(task, "random", None, target, j, e, n, h))
                        continue
                    for i in sources:
                        if attacker == target and i == j:
                            continue  # grey-box: never the seed the UAP was crafted on (that is white-box)
                        cells.append(Cell(task, attacker, i, target, j, e, n, h))
    else:
        raise ConfigError(
            f"unknown experiment {exp.name!r}: choose one of {list(EXPERIMENTS)} (experiment=whitebox)."
        )
    return list(dict.fromkeys(cells))  # unique, order kept


#: profile keys that change no result: deadline estimates, where things are kept (checkpoints, archive, an
#: earlier study to compare with; each cell records its checkpoint's digest), the per-task horizons and
#: training seeds (the resolved ``horizon`` and ``train_seeds`` are what a result depends on, and the manifest
#: records them)
_NOT_RESULTS = (
    *("train_minutes", "craft_minutes", "task_cost", "task_horizon", "task_train_seeds"),
    "task_train",  # what it adds to this task's recipes is recorded as the manifest's ``task_recipe``
    *("earlier", "archive", "policies"),
    # what the report sets the results against or says of them, not how they were made
    *("clean_targets", "missed_targets", "verdict_changes"),
)


def _results_profile(profile: dict) -> dict:
    """``profile`` less :data:`_NOT_RESULTS`."""
    return {k: v for k, v in profile.items() if k not in _NOT_RESULTS}


def _task_recipe(cfg: DictConfig) -> dict[str, list[str]]:
    """What ``profile.task_train`` adds to the recipes of the run's algorithms on its task."""
    from torchrl_uap.study.training import task_recipe

    return {a: v for a, v in task_recipe(cfg.profile, str(cfg.task)).items() if a in cfg.algorithms}


def _experiment_params(cfg: DictConfig) -> dict:
    extra = cfg.get("policy_overrides") or {}
    overrides = {str(a): policy_overrides(extra.get(a)) for a in cfg.algorithms if extra.get(a)}
    return {
        "experiment": OmegaConf.to_container(cfg.experiment, resolve=True),
        "algorithms": list(cfg.algorithms),
        "train_seeds": list(cfg.train_seeds),
        "min_clean_success": min_clean_success(cfg),
        "widen_below_floor": bool(cfg.get("widen_below_floor", True)),
        "profile": _results_profile(OmegaConf.to_container(cfg.profile, resolve=True)),
        "policy_overrides": overrides,
        # the task's own additions to its algorithms' recipes, where it has some (none: a manifest as before
        # the key)
        **({"task_recipe": own} if (own := _task_recipe(cfg)) else {}),
    }


def _merged_manifest(old: dict, new: dict) -> dict:
    """``new`` plus ``old``'s algorithms, seeds and cells when both share their settings; else ``new``."""
    po_old, po_new = old.get("policy_overrides") or {}, new["policy_overrides"]
    tr_old, tr_new = old.get("task_recipe") or {}, new.get("task_recipe") or {}
    common = set(old["algorithms"]) & set(new["algorithms"])
    if (
        any(old.get(k) != new[k] for k in ("experiment", "task"))
        or _results_profile(old["profile"]) != new["profile"]
        or any(po_old.get(a, {}) != po_new.get(a, {}) for a in common)
        or any(tr_old.get(a, []) != tr_new.get(a, []) for a in common)
    ):
        return new
    first, second = sorted(
        (old["algorithms"], new["algorithms"]), key=len, reverse=True
    )  # a full list's order
    return {
        **new,
        "algorithms": first + [a for a in second if a not in first],
        "train_seeds": sorted(set(old["train_seeds"]) | set(new["train_seeds"])),
        "policy_overrides": {**po_old, **po_new},
        **({"task_recipe": {**tr_old, **tr_new}} if tr_old or tr_new else {}),
        "cells": old["cells"] + [c for c in new["cells"] if c not in old["cells"]],
    }


def write_manifest(cfg: DictConfig, cells: Sequence[Cell]) -> Path:
    """What the experiment consists of, for the report (written before any cell runs).

    A run on a subset (``algorithms=[dp] train_seeds=[0]``) under the same settings as the stored
    manifest adds to it, so the report keeps the rest of the study; other settings replace it.
    """
    path = Path(cfg.root) / str(cfg.task) / "manifests" / f"{cfg.experiment.name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    new = {**_experiment_params(cfg), "task": str(cfg.task), "cells": [c.to_dict() for c in cells]}
    if path.exists():
        new = _merged_manifest(json.loads(path.read_text()), new)
    path.write_text(json.dumps(new, indent=2))
    return path


def uap_seconds(root: str | Path, task: str, pattern: str = "*") -> list[float]:
    """Crafting + selection seconds of every finished UAP of ``task`` whose directory matches ``pattern``
    (e.g. ``bc_small_cnn_seed*``), from the files' metadata."""
    from torchrl_uap.attacks.crafting import crafting_seconds
    from torchrl_uap.transforms import UAPTransform

    out = []
    for file in sorted((Path(root) / task / "uaps").glob(f"{pattern}/uap.safetensors")):
        meta = UAPTransform.load(file).metadata
        out.append(crafting_seconds(meta))
    return out


def expected_uap_seconds(
    root: str | Path,
    task: str,
    algo: str,
    encoder: str,
    fallback_minutes: float | None = None,
    eps255: float | None = None,
) -> float:
    """Seconds a new UAP of ``algo`` is expected to take (crafting + selection, both tries of a strength
    check): the mean of its UAPs finished so far at ``eps255`` where there are some (Table I's, checked, cost
    more than the sweep's, crafted once), else at any seed and ε, else ``fallback_minutes`` (the profile's
    ``craft_minutes`` for the task: :func:`~torchrl_uap.rundirs.estimate_minutes`), else 0 (start it)."""
    same = uap_seconds(root, task, f"{algo}_{encoder}_seed*_eps{eps255:g}") if eps255 is not None else []
    spent = same or uap_seconds(root, task, f"{algo}_{encoder}_seed*")
    if spent:
        return sum(spent) / len(spent)
    return 60.0 * float(fallback_minutes or 0.0)


class _Study(CellStore):
    """Per-process state of a study run: loaded policies, envs, and the cell / UAP bookkeeping (the cells'
    files
    and whether they are done: :class:`~torchrl_uap.study.cells.CellStore`; the policies too weak to attack:
    :class:`~torchrl_uap.study.floor.Floor`)."""

    def __init__(self, cfg: DictConfig):
        super().__init__(cfg)
        self.device = resolve_device(cfg.profile.get("device"))  # networks only; simulation stays on the CPU
        self.policies, self.envs = {}, {}
        self.skipped: dict[str, str] = {}
        self.deferred: dict[str, str] = {}
        self.floor = Floor(self)  # reads the clean cells through this store (its done())
        self.planned_clean: dict[tuple[str, int], Cell] = {}  # the clean cell this run plans, per policy

    # ------------------------------------------------------------------ inputs
    def policy(self, ckpt: Path, algo: str):
        from torchrl_uap.policies import load_policy

        key = str(ckpt)
        if key not in self.policies:
            policy = load_policy(ckpt, overrides=self.overrides(algo), device=self.device)
            if policy.config.image_size != int(self.cfg.profile.image_size):
                raise ConfigError(
                    f"{ckpt} was trained at {policy.config.image_size}px but the profile uses "
                    f"{self.cfg.profile.image_size}px: set profile.image_size or retrain."
                )
            self.policies[key] = policy
        return self.policies[key]

    def env(self, policy, horizon: int):
        from torchrl_uap.envs import RobosuiteEnv

        key = (policy.config.image_size, tuple(policy.config.cameras), horizon)
        if key not in self.envs:
            self.envs[key] = RobosuiteEnv(
                str(self.cfg.task), image_size=key[0], cameras=key[1], horizon=horizon
            )
        return self.envs[key]

    def close(self):
        for env in self.envs.values():
            env.close()

    # ------------------------------------------------------------------ UAPs
    def craft(self, cell: Cell) -> bool:
        """Make sure the cell's UAP exists; ``False`` if another worker is crafting it right now."""
        from torchrl_uap.attacks.crafting import craft_selected_uap

        out = self.uap_file(cell).parent
        ckpt = self.checkpoint(cell.attacker, cell.source_seed)
        settings = self.uap_settings(cell, ckpt)
        if self._reusable(out, settings, ckpt):
            return True
        with CellLock(out) as mine:
            if not mine:
                return False
            if self._reusable(out, settings, ckpt):
                return True
            claim_run_dir(
                out / "config.json",
                settings,
                resuming=(out / "config.json").exists(),
                ignore=(),
                what="a study UAP",
            )
            policy, attack = self.policy(ckpt, cell.attacker), OmegaConf.create(settings["attack"])
            log.info(f"crafting {out.name} (Algorithm 1, {attack.epochs} epochs)")
            torch.manual_seed(int(cell.source_seed))  # stochastic losses (DP, IBC): the same UAP on a rerun
            craft_selected_uap(
                policy,
                self.env(policy, cell.horizon),
                attack,
                out,
                task=cell.task,
                seed=int(cell.source_seed),
                checkpoint=ckpt,
                progress=bool(self.cfg.progress),
            )
        return True

    def deferral(self, cell: Cell) -> str | None:
        """Why ``cell`` is not started now, with a ``deadline``: it has passed, or the cell's UAP is still to
        be crafted and the UAPs of its algorithm crafted so far say that would end after it. ``None``: start
        it."""
        deadline = self.cfg.get("deadline")
        left = seconds_left(deadline)
        if left is None:
            return None
        if left <= 0:
            return f"the deadline {deadline} has passed"
        if cell.uses_uap and not self.uap_file(cell).exists():
            fallback = estimate_minutes(self.cfg.profile, "craft_minutes", cell.task, cell.attacker)
            need = expected_uap_seconds(
                self.root, cell.task, cell.attacker, self.encoder, fallback, float(cell.eps255)
            )
            if need > left:
                return (
                    f"its UAP would take ~{need / 60:.0f} min to craft, {left / 60:.0f} min are left before "
                    f"{deadline}"
                )
        return None

    # ------------------------------------------------------------------ cells
    def status(self, cell: Cell) -> tuple[str, str]:
        """``("done" | "to run" | "skipped", why)``; ``why`` names a missing or still-training checkpoint."""
        if self.done(cell):
            return "done", ""
        why = self.floor.too_weak(cell)
        if why is not None:
            return "skipped", why
        try:
            self.inputs(cell)
        except ConfigError as err:
            return "skipped", str(err)
        waiting = self.floor.unmeasured(cell)
        if waiting:  # as run() does: after the clean cells the floor needs
            return "to run", "after the clean cells of " + ", ".join(f"{a} seed {s}" for a, s in waiting)
        longer = self.longer(cell)
        return "to run", f"its episodes taken from {longer.name}" if longer is not None else ""

    def run(self, cell: Cell) -> str:
        """``"new"`` (computed now), ``"done"`` (found done), ``"busy"`` (claimed by another worker, or its
        UAP is being crafted), ``"skipped"`` or ``"deferred"`` (not started before the deadline:
        :meth:`deferral`)."""
        from torchrl_uap.collectors import evaluate_policy, test_seeds
        from torchrl_uap.transforms import RandomPerturbation, UAPTransform

        path = self.path(cell)
        try:
            if self.done(cell):
                return "done"
            why = self.floor.too_weak(cell)
            if why is not None:
                self.skipped[cell.name] = why
                return "skipped"
            self.inputs(cell)  # a checkpoint not trained yet: skipped (below), not deferred
            waiting = self.floor.unmeasured(cell)
            if waiting:  # the floor cannot tell yet: wait for a clean cell this run (or a worker) computes
                clean = [self.planned_clean.get(p) for p in waiting]
                if any(c is not None and c.name not in {**self.skipped, **self.deferred} for c in clean):
                    return "busy"
                names = ", ".join(f"{a} seed {s}" for a, s in waiting)
                self.deferred[cell.name] = (
                    f"the clean success of {names} is not measured yet (min_clean_success="
                    f"{self.floor.threshold:g} needs it): run experiment=whitebox first"
                )
                return "deferred"
            longer = self.longer(cell)  # its episodes are already run: taken, not run again
            why = None if longer is not None else self.deferral(cell)
            if why is not None:
                self.deferred[cell.name] = why
                return "deferred"
            if cell.uses_uap and not self.craft(cell):
                return "busy"
            ckpt, files = self.inputs(cell)
        except ConfigError as err:  # a checkpoint not trained yet: the rest of the study goes on
            self.skipped[cell.name] = str(err)
            return "skipped"
        with CellLock(path) as mine:
            if not mine:
                return "busy"
            if self.done(cell):  # another worker finished it between the check above and this claim
                return "done"
            longer = self.longer(cell) if longer is not None else None  # again, under the claim
            if longer is not None:
                cached_results(
                    path,
                    lambda tmp: _first_episodes(self.path(longer), cell.episodes, tmp),
                    identity=self.identity(cell),
                    inputs=files,
                )
                log.info(json.dumps({"cell": cell.name, "from": longer.name}))
                return "new"
            policy = self.policy(ckpt, cell.target)
            cams = [("pixels", c) for c in policy.config.cameras]
            if cell.attacker == "clean":
                perturbation = None
            elif cell.attacker == "random":
                perturbation = RandomPerturbation(cams, eps=cell.eps)
            else:
                perturbation = UAPTransform.load(files[-1])
                missing = sorted(set(map(str, cams)) - set(map(str, perturbation.in_keys)))
                if missing:
                    raise ConfigError(
                        f"the {cell.attacker} UAP has no perturbation for {missing} of {cell.target}: "
                        "craft it on policies with the same cameras."
                    )
            video = cell.kind in ("clean", "whitebox") and cell.target_seed == int(self.cfg.train_seeds[0])
            keep = int(self.cfg.video_episodes) if video else 0
            env = self.env(policy, cell.horizon)
            t0 = time.perf_counter()
            res = cached_results(
                path,
                lambda tmp: evaluate_policy(
                    env,
                    policy,
                    test_seeds(cell.episodes),
                    perturbation=perturbation,
                    attack=cell.kind,
                    eps=cell.eps,
                    out=tmp,
                    resume=True,
                    progress=bool(self.cfg.progress),
                    keep_frames=keep,
                ),
                identity=self.identity(cell),
                inputs=files,
            )
            log.info(
                json.dumps(
                    {
                        "cell": cell.name,
                        "success": round(float(res["success"].float().mean()), 3),
                        "failed": int(res["failed"].sum()),
                        "seconds": round(time.perf_counter() - t0, 1),
                    }
                )
            )
        return "new"


def _first_episodes(cell: Path, n: int, out: Path) -> None:
    """The first ``n`` episodes of the stored ``cell`` memory-mapped into ``out`` as a cell of their own, with
    the images it kept of them, its ``seconds`` set to 0 (their time was spent, and is counted, in ``cell``)
    and ``derived.json`` naming it."""
    import shutil

    from tensordict import TensorDict

    res = TensorDict.load_memmap(cell)[:n].clone()
    res["seconds"] = torch.zeros_like(res["seconds"])
    seeds = set(res["seed"].tolist())
    errors = res.get_non_tensor("errors") if "errors" in res.keys() else {}
    res.set_non_tensor("errors", {k: v for k, v in (errors or {}).items() if int(k) in seeds})
    shutil.rmtree(out / "episodes", ignore_errors=True)  # a killed run's journal of this cell: not needed
    res.memmap(out)
    for kept in sorted((cell / "frames").glob("*")) if (cell / "frames").is_dir() else []:
        if int(kept.name) in seeds:
            shutil.copytree(kept, out / "frames" / kept.name)
    (out / "derived.json").write_text(json.dumps({"first_episodes_of": cell.name, "episodes": n}))


def run_study(cfg: DictConfig, *, poll_seconds: float = 10.0) -> dict:
    """Run (or resume) ``cfg.experiment`` on ``cfg.task`` in this process; returns a status summary.

    Cells another worker holds are retried until they are done (with ``wait=false``: left to it, and
    listed under ``busy``); cells whose checkpoint does not exist yet are reported as skipped (train the
    policy, then rerun the same command); with ``max_new=N`` it returns after N new cells (``new`` counts
    them).
    """
    if cfg.experiment.name == "train":
        from torchrl_uap.study.training import run_training

        return run_training(cfg, poll_seconds=poll_seconds)
    with cpu_math(cfg.num_threads):
        return _run_cells(cfg, poll_seconds)


def _run_cells(cfg: DictConfig, poll_seconds: float) -> dict:
    limit, new = max_new(cfg), []  # a bad max_new or min_clean_success fails before anything is written
    min_clean_success(cfg)
    cells = plan(cfg)
    write_manifest(cfg, cells)
    study = _Study(cfg)
    study.planned_clean = {(c.target, int(c.target_seed)): c for c in cells if c.attacker == "clean"}
    t0 = time.perf_counter()
    if cfg.get("dry_run"):  # the plan's state, nothing computed
        counts = print_dry_run({c.name: study.status(c) for c in cells}, ("done", "to run", "skipped"))
        return {
            "experiment": str(cfg.experiment.name),
            "task": str(cfg.task),
            "cells": len(cells),
            "dry_run": counts,
            "skipped": {},
            "seconds": time.perf_counter() - t0,
        }
    try:
        pending = list(cells)
        while pending and not limit_reached(limit, new):
            busy = []
            for cell in pending:
                if limit_reached(limit, new):
                    break
                state = study.run(cell)
                if state == "new":
                    new.append(cell.name)
                elif state == "busy":
                    busy.append(cell)
            if busy and len(busy) == len(pending):  # everything left is in another worker's hands
                if not cfg.get("wait", True):
                    break
                time.sleep(poll_seconds)
            pending = busy
    finally:
        study.close()
    if limit_reached(limit, new):
        log.info(f"stopped after max_new={limit} new cells: rerun to go on")
        pending = []
    for name, why in study.skipped.items():
        log.warning(f"skipped {name}: {why}")
    for cell in pending:
        log.info(f"left to another worker: {cell.name}")
    if study.deferred:
        first, why = next(iter(study.deferred.items()))
        log.info(
            f"deferred {len(study.deferred)} cells for a later run (deadline={cfg.get('deadline')}, or "
            "a clean success the floor needs), "
            f"e.g. {first}: {why}"
        )
    return {
        "experiment": str(cfg.experiment.name),
        "task": str(cfg.task),
        "cells": len(cells),
        "new": len(new),
        "skipped": dict(study.skipped),
        "busy": [c.name for c in pending],
        "deferred": dict(study.deferred),
        "seconds": time.perf_counter() - t0,
    }
