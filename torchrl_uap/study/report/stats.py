"""The report's statistics: a table entry (:class:`_Stat`: the values it averages over training seeds or seed
pairs, how many it should have, the episodes behind each), its mean(std), and the bootstrap that draws the entries
again from their episodes (:func:`_redrawn`) to tell how firmly episode noise leaves a verdict.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence

__all__ = ["mean_std"]


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single value)."""
    values = list(values)
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)


class _Stat:
    """The values a table entry averages, and how many it should have had; ``episodes``: the episodes behind each
    value, where known — ``{test seed: success}`` where the cell's episodes are stored, else their number (the
    paper's means)."""

    def __init__(self, values: list[float], expected: int, episodes: list[dict[int, float] | int] | None = None):
        self.values, self.expected, self.episodes = values, expected, episodes

    @property
    def mean(self) -> float | None:
        return mean_std(self.values)[0] if self.values else None

    @property
    def complete(self) -> bool:
        return bool(self.values) and len(self.values) == self.expected

    def __str__(self) -> str:
        if not self.values:
            return "–"
        m, s = mean_std(self.values)
        note = "" if len(self.values) == self.expected else f" [{len(self.values)}/{self.expected}]"
        if len(self.values) == 1:  # one training seed in: there is no spread over seeds to state
            return f"{m:.2f}{note}"
        return f"{m:.2f}({s:.2f}){note}"


def _stat(cells: dict, keys: list[tuple]) -> _Stat:
    run = [k for k in keys if k in cells]  # with their episodes by test seed where stored, else their number
    return _Stat([cells[k]["success"] for k in run], len(keys), [cells[k].get("by_seed") or k[5] for k in run])


#: how many times :func:`~torchrl_uap.study.report.verdicts._stability` draws the episodes again, and the share of
#: those draws a verdict must keep to count as beyond episode noise
_REDRAWS, _FIRM = 200, 0.9


def _redrawn(rng, *tables: dict) -> list[dict]:
    """``tables`` (entries keyed by task first) with each value drawn again from its episodes: where they are
    stored, a bootstrap over the task's test seeds — one Poisson(1) weight per (task, test seed), the same in every
    cell of every table that ran that seed, so that an attacked cell and its clean reference on the same initial
    conditions move together; where only their number is known, binomial at the value's rate; values without
    episodes kept."""
    weights: dict[tuple[str, int], int] = {}

    def again(task: str, value: float, episodes: dict[int, float] | int) -> float:
        if not isinstance(episodes, dict):
            return rng.binomial(episodes, value) / episodes
        for seed in episodes:
            if (task, seed) not in weights:
                weights[(task, seed)] = int(rng.poisson(1.0))
        total = sum(weights[(task, seed)] for seed in episodes)
        return (sum(weights[(task, seed)] * success for seed, success in episodes.items()) / total
                if total else value)

    return [{k: s if not s.episodes else
             _Stat([again(k[0], v, e) for v, e in zip(s.values, s.episodes)], s.expected, s.episodes)
             for k, s in stats.items()} for stats in tables]
