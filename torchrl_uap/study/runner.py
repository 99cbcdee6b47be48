"""The study: white-box table, ε sweep and grey-/black-box transfer as sets of resumable cells.

A **cell** is one (task, attacker, source seed, target, target seed, ε, episodes, horizon)
evaluation: the target policy rolled out on the test seeds under the attacker's perturbation
(``clean``: none; ``random``: uniform noise; an algorithm's name: the UAP crafted on that
algorithm's ``source_seed`` checkpoint). Each experiment is just the list of cells it needs
(:func:`plan`); cells shared by two experiments are computed once. Every cell is a memory-mapped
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

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_uap.errors import ConfigError
from torchrl_uap.rundirs import (CellLock, cached_results, changed_settings, claim_run_dir, file_digest, is_complete,
                                 policy_overrides)
from torchrl_uap.study.queue import (estimate_minutes, limit_reached, max_new, print_dry_run, seconds_left,
                                     training_in_progress)
from torchrl_uap.runtime import cpu_math, resolve_device

__all__ = ["Cell", "plan", "run_study", "uap_dir", "uap_seconds", "EXPERIMENTS"]

EXPERIMENTS = ("train", "whitebox", "eps_sweep", "transfer")


@dataclasses.dataclass(frozen=True)
class Cell:
    """One evaluation of the study.

    Examples:
        >>> Cell("lift", "bc", 0, "dp", 2, 16, 10, 200).name
        'bc_seed0__dp_seed2__eps16_n10_h200'
        >>> Cell("lift", "bc", 0, "dp", 2, 16, 10, 200).kind, Cell("lift", "dp", 0, "dp", 2, 16, 10, 200).kind
        ('blackbox', 'greybox')
    """

    task: str
    attacker: str  # "clean" | "random" | the algorithm whose UAP is applied
    source_seed: int | None  # training seed of the UAP's source policy (None for clean / random)
    target: str
    target_seed: int
    eps255: float  # ε in units of 1/255 of the [0, 1] pixel range
    episodes: int
    horizon: int

    @property
    def eps(self) -> float:
        return float(self.eps255) / 255.0

    @property
    def uses_uap(self) -> bool:
        return self.attacker not in ("clean", "random")

    @property
    def kind(self) -> str:
        if not self.uses_uap:
            return self.attacker
        if self.attacker != self.target:
            return "blackbox"
        return "whitebox" if self.source_seed == self.target_seed else "greybox"

    @property
    def name(self) -> str:
        source = f"_seed{self.source_seed}" if self.source_seed is not None else ""
        return (f"{self.attacker}{source}__{self.target}_seed{self.target_seed}__eps{self.eps255:g}"
                f"_n{self.episodes}_h{self.horizon}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _seeds(values) -> list[int]:
    seeds = [int(s) for s in values]
    if not seeds:
        raise ConfigError("train_seeds is empty: list the training seeds of the study, e.g. train_seeds=[0,1,2].")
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
                    cells.append(Cell(task, "clean", None, algo, s, 0, n, h) if e == 0
                                  else Cell(task, algo, s, algo, s, e, n, h))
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
        raise ConfigError(f"unknown experiment {exp.name!r}: choose one of {list(EXPERIMENTS)} (experiment=whitebox).")
    return list(dict.fromkeys(cells))  # unique, order kept


def min_clean_success(cfg: DictConfig) -> float | None:
    """``cfg.min_clean_success`` as a number in [0, 1] (``None``: attack every policy); a one-line error otherwise."""
    value = cfg.get("min_clean_success")
    if value is None:
        return None
    try:
        floor = float(value)
    except (TypeError, ValueError):
        floor = math.nan
    if not 0.0 <= floor <= 1.0:
        raise ConfigError(f"min_clean_success={value} is not a success rate: use a number in [0, 1], e.g. "
                          "min_clean_success=0.2, or min_clean_success=null to attack every policy.")
    return floor


def uap_dir(root: Path, task: str, algo: str, encoder: str, seed: int, eps255: float) -> Path:
    return Path(root) / task / "uaps" / f"{algo}_{encoder}_seed{seed}_eps{eps255:g}"


def _results_profile(profile: dict) -> dict:
    """``profile`` less the keys that only time a run against its deadline (they change no result) and the
    per-task horizons (the resolved ``horizon`` is what a result depends on)."""
    return {k: v for k, v in profile.items() if k not in ("train_minutes", "craft_minutes", "task_cost", "task_horizon")}


def _experiment_params(cfg: DictConfig) -> dict:
    extra = cfg.get("policy_overrides") or {}
    overrides = {str(a): policy_overrides(extra.get(a)) for a in cfg.algorithms if extra.get(a)}
    return {"experiment": OmegaConf.to_container(cfg.experiment, resolve=True), "algorithms": list(cfg.algorithms),
            "train_seeds": list(cfg.train_seeds), "min_clean_success": min_clean_success(cfg),
            "widen_below_floor": bool(cfg.get("widen_below_floor", True)),
            "profile": _results_profile(OmegaConf.to_container(cfg.profile, resolve=True)), "policy_overrides": overrides}


def _merged_manifest(old: dict, new: dict) -> dict:
    """``new`` plus ``old``'s algorithms, seeds and cells when both share their settings; else ``new``."""
    po_old, po_new = old.get("policy_overrides") or {}, new["policy_overrides"]
    common = set(old["algorithms"]) & set(new["algorithms"])
    if (any(old.get(k) != new[k] for k in ("experiment", "task")) or _results_profile(old["profile"]) != new["profile"]
            or any(po_old.get(a, {}) != po_new.get(a, {}) for a in common)):
        return new
    first, second = sorted((old["algorithms"], new["algorithms"]), key=len, reverse=True)  # a full list's order
    return {**new, "algorithms": first + [a for a in second if a not in first],
            "train_seeds": sorted(set(old["train_seeds"]) | set(new["train_seeds"])),
            "policy_overrides": {**po_old, **po_new},
            "cells": old["cells"] + [c for c in new["cells"] if c not in old["cells"]]}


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
    from torchrl_uap.transforms import UAPTransform

    out = []
    for file in sorted((Path(root) / task / "uaps").glob(f"{pattern}/uap.safetensors")):
        meta = UAPTransform.load(file).metadata
        out.append(float(meta.get("craft_seconds", 0.0)) + float(meta.get("select_seconds", 0.0)))
    return out


def expected_uap_seconds(root: str | Path, task: str, algo: str, encoder: str,
                         fallback_minutes: float | None = None) -> float:
    """Seconds a new UAP of ``algo`` is expected to take (crafting + selection): the mean of its UAPs finished
    so far (any seed and ε), else ``fallback_minutes`` (the profile's ``craft_minutes`` for the task:
    :func:`~torchrl_uap.rundirs.estimate_minutes`), else 0 (start it)."""
    spent = uap_seconds(root, task, f"{algo}_{encoder}_seed*")
    if spent:
        return sum(spent) / len(spent)
    return 60.0 * float(fallback_minutes or 0.0)


class _Study:
    """Per-process state of a study run: loaded policies, envs, and the cell / UAP bookkeeping."""

    def __init__(self, cfg: DictConfig):
        self.cfg = cfg
        self.root = Path(cfg.root)
        self.encoder = str(cfg.profile.encoder)
        self.device = resolve_device(cfg.profile.get("device"))  # networks only; simulation stays on the CPU
        self.policies, self.envs = {}, {}
        self.skipped: dict[str, str] = {}
        self.deferred: dict[str, str] = {}
        self.floor = min_clean_success(cfg)
        self.clean_rates: dict[tuple, float] = {}  # found once, kept: a complete clean cell does not change

    # ------------------------------------------------------------------ inputs
    def checkpoint(self, algo: str, seed: int) -> Path:
        from torchrl_uap.policies.checkpoint import find_checkpoint

        ckpt = find_checkpoint(str(self.cfg.task), algo, self.encoder, seed)
        if training_in_progress(ckpt.parent):  # its best may still change: evaluating it now would be wasted
            raise ConfigError(f"{ckpt.parent} is still training (or stopped before its last epoch): finish it "
                              "(experiment=train resumes it), then rerun.")
        return ckpt

    def overrides(self, algo: str) -> dict:
        """Inference-time options this study sets for ``algo``'s checkpoints (``policy_overrides.<algo>``)."""
        return policy_overrides((self.cfg.get("policy_overrides") or {}).get(algo))

    def policy(self, ckpt: Path, algo: str):
        from torchrl_uap.policies import load_policy

        key = str(ckpt)
        if key not in self.policies:
            policy = load_policy(ckpt, overrides=self.overrides(algo), device=self.device)
            if policy.config.image_size != int(self.cfg.profile.image_size):
                raise ConfigError(f"{ckpt} was trained at {policy.config.image_size}px but the profile uses "
                                  f"{self.cfg.profile.image_size}px: set profile.image_size or retrain.")
            self.policies[key] = policy
        return self.policies[key]

    def env(self, policy, horizon: int):
        from torchrl_uap.envs import RobosuiteEnv

        key = (policy.config.image_size, tuple(policy.config.cameras), horizon)
        if key not in self.envs:
            self.envs[key] = RobosuiteEnv(str(self.cfg.task), image_size=key[0], cameras=key[1], horizon=horizon)
        return self.envs[key]

    def close(self):
        for env in self.envs.values():
            env.close()

    # ------------------------------------------------------------------ policies too weak to attack
    def clean_success(self, task: str, algo: str, seed: int, horizon: int) -> float | None:
        """Clean success of ``algo`` seed ``seed`` at ``horizon``: its stored clean cell with the most episodes
        (the white-box one, or a sweep's), ``None`` while none is done."""
        from tensordict import TensorDict

        key = (task, algo, seed, horizon)
        if key not in self.clean_rates:
            found = []
            for path in (self.root / task / "cells").glob(f"clean__{algo}_seed{seed}__eps0_n*_h{horizon}"):
                n = path.name.rsplit("_n", 1)[1].split("_h")[0]
                cell = Cell(task, "clean", None, algo, seed, 0, int(n), horizon) if n.isdigit() else None
                if cell is not None and cell.name == path.name and self.done(cell):
                    found.append((cell.episodes, path))
            if not found:
                return None
            self.clean_rates[key] = float(TensorDict.load_memmap(max(found)[1])["success"].float().mean())
        return self.clean_rates[key]

    def not_widened(self, algo: str, seed: int) -> str | None:
        """Why seed ``seed`` of ``algo`` is neither trained nor run: with ``widen_below_floor=false``, ``algo``'s
        first training seed has a stored clean success below ``min_clean_success`` (an algorithm that does not do
        the task on one seed gets no more seeds' training time). ``None``: train and run it."""
        first = int(self.cfg.train_seeds[0])
        if self.floor is None or self.cfg.get("widen_below_floor", True) or int(seed) == first:
            return None
        rate = self.clean_success(str(self.cfg.task), algo, first, int(self.cfg.profile.horizon))
        if rate is None or rate >= self.floor:
            return None
        return (f"{algo}'s first training seed ({first}) has clean success {rate:.2f}, below min_clean_success="
                f"{self.floor:g}: its other seeds are not trained nor run (widen_below_floor=true runs them)")

    def too_weak(self, cell: Cell) -> str | None:
        """Why ``cell`` is not run: the policy it perturbs, or the one its UAP comes from, has a clean success
        below ``min_clean_success`` (a policy that seldom does the task has too little to lose to measure, and
        its UAP tests no transfer between working policies), or is a seed :meth:`not_widened`. ``None``: run it
        (also while that clean cell is not done)."""
        if self.floor is None:
            return None
        policies = [(cell.target, cell.target_seed)] + ([(cell.attacker, cell.source_seed)] if cell.uses_uap else [])
        for algo, seed in dict.fromkeys(policies):
            if (why := self.not_widened(algo, seed)) is not None:
                return why
        if cell.attacker == "clean":
            return None
        for algo, seed in dict.fromkeys(policies):
            rate = self.clean_success(cell.task, algo, seed, cell.horizon)
            if rate is not None and rate < self.floor:
                return (f"{algo} seed {seed}'s clean success {rate:.2f} is below min_clean_success={self.floor:g}: "
                        "not attacked, nor used to attack (min_clean_success=null runs it)")
        return None

    # ------------------------------------------------------------------ UAPs
    def uap_file(self, cell: Cell) -> Path:
        return uap_dir(self.root, cell.task, cell.attacker, self.encoder, cell.source_seed, cell.eps255) / "uap.safetensors"

    def craft(self, cell: Cell) -> bool:
        """Make sure the cell's UAP exists; ``False`` if another worker is crafting it right now."""
        from torchrl_uap.attacks.pipeline import craft_selected_uap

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
            claim_run_dir(out / "config.json", settings, resuming=(out / "config.json").exists(), ignore=(),
                          what="a study UAP")
            policy, attack = self.policy(ckpt, cell.attacker), OmegaConf.create(settings["attack"])
            print(f"crafting {out.name} (Algorithm 1, {attack.epochs} epochs)")
            torch.manual_seed(int(cell.source_seed))  # stochastic losses (DP, IBC): the same UAP on a rerun
            craft_selected_uap(policy, self.env(policy, cell.horizon), attack, out, task=cell.task,
                               seed=int(cell.source_seed), checkpoint=ckpt, progress=bool(self.cfg.progress))
        return True

    def uap_settings(self, cell: Cell, ckpt: Path) -> dict:
        """What the cell's UAP is crafted with (its directory's ``config.json``)."""
        attack = OmegaConf.merge(self.cfg.attack, {"eps": cell.eps})
        return {"attack": OmegaConf.to_container(attack, resolve=True), "checkpoint": str(ckpt),
                "weights": file_digest(ckpt / "model.safetensors"), "task": cell.task, "horizon": cell.horizon,
                "policy_overrides": self.overrides(cell.attacker)}

    @staticmethod
    def _reusable(out: Path, settings: dict, ckpt: Path) -> bool:
        """Whether ``out`` holds a finished UAP made with ``settings``; one made otherwise is refused, not reused."""
        if not (out / "uap.safetensors").exists():
            return False
        if not (out / "config.json").exists():
            raise ConfigError(f"{out} holds a UAP without the config.json it was crafted with: delete that "
                              "directory to craft it again.")
        changed = changed_settings(json.loads((out / "config.json").read_text()), settings)
        if "weights" in changed:
            raise ConfigError(f"{out} was crafted on other weights than {ckpt} holds now (retrained?): "
                              "delete that directory to craft it again.")
        if changed:
            raise ConfigError(f"{out} was crafted with other settings ({', '.join(changed)}) than this run asks for: "
                              "delete that directory to craft it again, or set root= to a new study directory.")
        return True

    def deferral(self, cell: Cell) -> str | None:
        """Why ``cell`` is not started now, with a ``deadline``: it has passed, or the cell's UAP is still to be
        crafted and the UAPs of its algorithm crafted so far say that would end after it. ``None``: start it."""
        deadline = self.cfg.get("deadline")
        left = seconds_left(deadline)
        if left is None:
            return None
        if left <= 0:
            return f"the deadline {deadline} has passed"
        if cell.uses_uap and not self.uap_file(cell).exists():
            fallback = estimate_minutes(self.cfg.profile, "craft_minutes", cell.task, cell.attacker)
            need = expected_uap_seconds(self.root, cell.task, cell.attacker, self.encoder, fallback)
            if need > left:
                return f"its UAP would take ~{need / 60:.0f} min to craft, {left / 60:.0f} min are left before {deadline}"
        return None

    # ------------------------------------------------------------------ cells
    def inputs(self, cell: Cell) -> tuple[Path, list[Path]]:
        """The target checkpoint and the files the cell's result depends on; ``ConfigError`` if one is missing,
        still training, or (a stored UAP) made with other settings than this run's."""
        ckpt = self.checkpoint(cell.target, cell.target_seed)
        files = [ckpt / "model.safetensors"]
        if cell.uses_uap:
            files.append(self.uap_file(cell))
            source = self.checkpoint(cell.attacker, cell.source_seed)
            self._reusable(files[-1].parent, self.uap_settings(cell, source), source)
        return ckpt, files

    def identity(self, cell: Cell) -> dict:
        from torchrl_uap.collectors import test_seeds

        seeds = test_seeds(cell.episodes)
        return {"cell": cell.to_dict(), "seeds": [seeds[0], seeds[-1]], "encoder": self.encoder,
                "policy_overrides": self.overrides(cell.target)}

    def path(self, cell: Cell) -> Path:
        return self.root / cell.task / "cells" / cell.name

    def done(self, cell: Cell) -> bool:
        try:
            ckpt, files = self.inputs(cell)
        except ConfigError:
            return False
        if cell.uses_uap and not files[-1].exists():
            return False
        return is_complete(self.path(cell), self.identity(cell), files)

    def status(self, cell: Cell) -> tuple[str, str]:
        """``("done" | "to run" | "skipped", why)``; ``why`` names a missing or still-training checkpoint."""
        if self.done(cell):
            return "done", ""
        why = self.too_weak(cell)
        if why is not None:
            return "skipped", why
        try:
            self.inputs(cell)
        except ConfigError as err:
            return "skipped", str(err)
        return "to run", ""

    def run(self, cell: Cell) -> str:
        """``"new"`` (computed now), ``"done"`` (found done), ``"busy"`` (claimed by another worker, or its UAP is
        being crafted), ``"skipped"`` or ``"deferred"`` (not started before the deadline: :meth:`deferral`)."""
        from torchrl_uap.collectors import evaluate_policy, test_seeds
        from torchrl_uap.transforms import RandomPerturbation, UAPTransform

        path = self.path(cell)
        try:
            if self.done(cell):
                return "done"
            why = self.too_weak(cell)
            if why is not None:
                self.skipped[cell.name] = why
                return "skipped"
            self.inputs(cell)  # a checkpoint not trained yet: skipped (below), not deferred
            why = self.deferral(cell)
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
                    raise ConfigError(f"the {cell.attacker} UAP has no perturbation for {missing} of {cell.target}: "
                                      "craft it on policies with the same cameras.")
            video = cell.kind in ("clean", "whitebox") and cell.target_seed == int(self.cfg.train_seeds[0])
            keep = int(self.cfg.video_episodes) if video else 0
            env = self.env(policy, cell.horizon)
            t0 = time.perf_counter()
            res = cached_results(path, lambda tmp: evaluate_policy(
                env, policy, test_seeds(cell.episodes), perturbation=perturbation, attack=cell.kind, eps=cell.eps,
                out=tmp, progress=bool(self.cfg.progress), keep_frames=keep), identity=self.identity(cell),
                inputs=files)
            print(json.dumps({"cell": cell.name, "success": round(float(res["success"].float().mean()), 3),
                              "failed": int(res["failed"].sum()), "seconds": round(time.perf_counter() - t0, 1)}))
        return "new"


def run_study(cfg: DictConfig, *, poll_seconds: float = 10.0) -> dict:
    """Run (or resume) ``cfg.experiment`` on ``cfg.task`` in this process; returns a status summary.

    Cells another worker holds are retried until they are done (with ``wait=false``: left to it, and
    listed under ``busy``); cells whose checkpoint does not exist yet are reported as skipped (train the
    policy, then rerun the same command); with ``max_new=N`` it returns after N new cells (``new`` counts them).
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
    t0 = time.perf_counter()
    if cfg.get("dry_run"):  # the plan's state, nothing computed
        counts = print_dry_run({c.name: study.status(c) for c in cells}, ("done", "to run", "skipped"))
        return {"experiment": str(cfg.experiment.name), "task": str(cfg.task), "cells": len(cells),
                "dry_run": counts, "skipped": {}, "seconds": time.perf_counter() - t0}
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
        print(f"stopped after max_new={limit} new cells: rerun to go on")
        pending = []
    for name, why in study.skipped.items():
        print(f"skipped {name}: {why}")
    for cell in pending:
        print(f"left to another worker: {cell.name}")
    if study.deferred:
        first, why = next(iter(study.deferred.items()))
        print(f"deferred {len(study.deferred)} cells for a later run (deadline={cfg.get('deadline')}), e.g. {first}: {why}")
    return {"experiment": str(cfg.experiment.name), "task": str(cfg.task), "cells": len(cells), "new": len(new),
            "skipped": dict(study.skipped), "busy": [c.name for c in pending], "deferred": dict(study.deferred),
            "seconds": time.perf_counter() - t0}
