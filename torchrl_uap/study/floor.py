"""The study's floor rule: which policy seeds are too weak to attack, and which seeds are not widened to.

A policy seed whose clean success (its stored clean cell with the most episodes) is below
``min_clean_success`` is not attacked, nor used to attack (:meth:`Floor.too_weak`); with
``widen_below_floor=false`` an algorithm whose first training seed is below it gets no other seed, neither
trained nor run (:meth:`Floor.not_widened`). The runner (:mod:`~torchrl_uap.study.runner`) applies it to
cells, the ``train`` experiment (:mod:`~torchrl_uap.study.training`) to checkpoints; both read the clean
cells through a
:class:`~torchrl_uap.study.cells.CellStore`.
"""

from __future__ import annotations

import math

from omegaconf import DictConfig

from torchrl_uap.errors import ConfigError
from torchrl_uap.study.cells import Cell, CellStore

__all__ = ["Floor", "min_clean_success"]


def min_clean_success(cfg: DictConfig) -> float | None:
    """``cfg.min_clean_success`` as a number in [0, 1] (``None``: attack every policy); a one-line error
    otherwise."""
    value = cfg.get("min_clean_success")
    if value is None:
        return None
    try:
        floor = float(value)
    except (TypeError, ValueError):
        floor = math.nan
    if not 0.0 <= floor <= 1.0:
        raise ConfigError(
            f"min_clean_success={value} is not a success rate: use a number in [0, 1], e.g. "
            "min_clean_success=0.2, or min_clean_success=null to attack every policy."
        )
    return floor


class Floor:
    """The floor rule of a study, over the clean cells of ``store`` (its config's ``min_clean_success`` and
    ``widen_below_floor``); ``threshold``: the floor, ``None`` to attack every policy.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"root": "no_study_here", "task": "lift", "train_seeds": [0, 1],
        ...                         "min_clean_success": 0.2, "widen_below_floor": False,
        ...                         "profile": {"encoder": "small_cnn", "horizon": 200}})
        >>> floor = Floor(CellStore(cfg))  # no clean cell stored yet: every seed is trained and run
        >>> cell = Cell("lift", "bc", 1, "bc", 1, 16, 10, 200)
        >>> floor.threshold, floor.not_widened("bc", 1), floor.too_weak(cell)
        (0.2, None, None)
    """

    def __init__(self, store: CellStore):
        self.store = store
        self.threshold = min_clean_success(store.cfg)
        self.clean_rates: dict[tuple, tuple[int, float]] = {}  # (episodes, success) of the longest found

    def clean_success(self, task: str, algo: str, seed: int, horizon: int) -> float | None:
        """Clean success of ``algo`` seed ``seed`` at ``horizon``: its stored clean cell with the most
        episodes (the white-box one, or a sweep's), ``None`` while none is done; a longer one stored later
        replaces a shorter one found earlier."""
        from tensordict import TensorDict

        key = (task, algo, seed, horizon)
        known = self.clean_rates.get(key, (0, None))[0]
        stored = {}
        for path in (self.store.root / task / "cells").glob(f"clean__{algo}_seed{seed}__eps0_n*_h{horizon}"):
            n = path.name.rsplit("_n", 1)[1].split("_h")[0]
            cell = Cell(task, "clean", None, algo, seed, 0, int(n), horizon) if n.isdigit() else None
            if cell is not None and cell.name == path.name and cell.episodes > known:
                stored[cell] = path
        for cell in sorted(stored, key=lambda c: -c.episodes):  # a complete clean cell does not change
            if self.store.done(cell):
                rate = float(TensorDict.load_memmap(stored[cell])["success"].float().mean())
                self.clean_rates[key] = (cell.episodes, rate)
                break
        return self.clean_rates[key][1] if key in self.clean_rates else None

    def not_widened(self, algo: str, seed: int) -> str | None:
        """Why seed ``seed`` of ``algo`` is neither trained nor run: with ``widen_below_floor=false``,
        ``algo``'s first training seed has a stored clean success below ``min_clean_success`` (an algorithm
        that does not do the task on one seed gets no more seeds' training time). ``None``: train and run
        it."""
        first = int(self.store.cfg.train_seeds[0])
        if self.threshold is None or self.store.cfg.get("widen_below_floor", True) or int(seed) == first:
            return None
        rate = self.clean_success(str(self.store.cfg.task), algo, first, int(self.store.cfg.profile.horizon))
        if rate is None or rate >= self.threshold:
            return None
        return (
            f"{algo}'s first training seed ({first}) has clean success {rate:.2f}, below min_clean_success="
            f"{self.threshold:g}: its other seeds are not trained nor run (widen_below_floor=true runs them)"
        )

    def _policies(self, cell: Cell) -> list[tuple[str, int]]:
        """The policies ``cell`` perturbs or takes its UAP from."""
        policies = [(cell.target, cell.target_seed)] + (
            [(cell.attacker, cell.source_seed)] if cell.uses_uap else []
        )
        return list(dict.fromkeys(policies))

    def unmeasured(self, cell: Cell) -> list[tuple[str, int]]:
        """The policies of an attacked ``cell`` whose clean success the floor needs and no clean cell has
        given yet (none without a floor, or for a clean cell): the cell waits for them, so that a policy
        below the floor is never attacked because its clean cell was still running."""
        if self.threshold is None or cell.attacker == "clean":
            return []
        return [
            (a, s)
            for a, s in self._policies(cell)
            if self.clean_success(cell.task, a, s, cell.horizon) is None
        ]

    def too_weak(self, cell: Cell) -> str | None:
        """Why ``cell`` is not run: the policy it perturbs, or the one its UAP comes from, has a clean success
        below ``min_clean_success`` (a policy that seldom does the task has too little to lose to measure, and
        its UAP tests no transfer between working policies), or is a seed :meth:`not_widened`. ``None``: run
        it, as far as it knows (while that clean cell is not done: :meth:`unmeasured`)."""
        if self.threshold is None:
            return None
        policies = self._policies(cell)
        for algo, seed in policies:
            if (why := self.not_widened(algo, seed)) is not None:
                return why
        if cell.attacker == "clean":
            return None
        for algo, seed in policies:
            rate = self.clean_success(cell.task, algo, seed, cell.horizon)
            if rate is not None and rate < self.threshold:
                return (
                    f"{algo} seed {seed}'s clean success {rate:.2f} is below "
                    f"min_clean_success={self.threshold:g}: not attacked, nor used to attack "
                    "(min_clean_success=null runs it)"
                )
        return None
