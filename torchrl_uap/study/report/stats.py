"""The report's statistics: a table entry (:class:`_Stat`: the values it averages over training seeds or seed
pairs, how many it should have, the episodes and training seeds behind each), its mean(std), and the
hierarchical bootstrap that draws the entries again — training seeds, then episodes (:func:`_redrawn`) — to
tell how firmly a verdict stands.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import statistics
from collections.abc import Sequence

__all__ = ["mean_std"]


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single value)."""
    values = list(values)
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)


class _Stat:
    """The values a table entry averages, and how many it should have had; ``episodes``: the episodes behind
    each value, where known — ``{test seed: success}`` where the cell's episodes are stored, else their
    number (the paper's means); ``seeds``: the training seeds behind each value, where known — ``((algorithm,
    seed), ...)``, the attacked policy's and, for a transferred UAP, its source policy's; ``spread``: for a
    value that is a mean over training seeds known only by its mean and standard deviation (the paper's),
    ``(seeds, their std)``, which a redraw draws the seeds' values from before their episodes."""

    def __init__(
        self,
        values: list[float],
        expected: int,
        episodes: list[dict[int, float] | int] | None = None,
        seeds: list[tuple[tuple[str, int], ...]] | None = None,
        spread: tuple[int, float] | None = None,
    ):
        self.values, self.expected, self.episodes, self.seeds = values, expected, episodes, seeds
        self.spread = spread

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


def _policies(key: tuple) -> tuple[tuple[str, int], ...]:
    """The trained policies a cell depends on (``(algorithm, training seed)``): its target, and its UAP's
    source."""
    attacker, source_seed, target, target_seed = key[:4]
    own = ((target, int(target_seed)),)
    if source_seed is None or (attacker, source_seed) == (target, target_seed):
        return own
    return own + ((attacker, int(source_seed)),)


def _stat(cells: dict, keys: list[tuple]) -> _Stat:
    run = [k for k in keys if k in cells]  # with their episodes by test seed where stored, else their number
    return _Stat(
        [cells[k]["success"] for k in run],
        len(keys),
        [cells[k].get("by_seed") or k[5] for k in run],
        [_policies(k) for k in run],
    )


#: how many times :func:`~torchrl_uap.study.report.verdicts._stability` draws the entries again, and the
#: share of those draws a verdict must keep to count as firm
_REDRAWS, _FIRM = 1000, 0.9
#: the least share of the redraws that must be able to judge a verdict (a grey-box entry needs two different
#: seeds drawn) for its share to count as firm: the draws that cannot are those of the least seed variety
_MIN_JUDGED = 0.5


@dataclasses.dataclass(frozen=True)
class _Firmness:
    """How firmly a verdict stands: of the ``judged`` redraws (out of ``draws``) that could judge it, the
    ``share`` in which the same rule reached the same verdict; ``seeds``: the fewest training seeds any
    algorithm behind it has (``None``: not known). On one seed every redraw draws that seed again, so the
    share is the episodes' noise alone and says nothing of training's: such a verdict is not firm.

    >>> f = _Firmness(0.75, 12, 200)
    >>> str(f), f.kept(), f.firm
    ('75% of 12', '75% of the 12 of 200 redraws that can judge it', False)
    >>> _Firmness(0.95, 200, 200).kept("episode redraws")
    '95% of episode redraws'
    >>> one = _Firmness(0.95, 200, 200, seeds=1)
    >>> one.kept(), one.firm, _Firmness(0.95, 200, 200, seeds=2).kept()
    ("95% of redraws; one training seed: its episodes' noise only", False, '95% of redraws; 2 training seeds')
    """

    share: float
    judged: int
    draws: int
    seeds: int | None = None

    @property
    def firm(self) -> bool:
        one_seed = self.seeds is not None and self.seeds < 2
        return self.judged >= _MIN_JUDGED * self.draws and self.share >= _FIRM and not one_seed

    def __str__(self) -> str:
        return (
            f"{self.share:.0%}"
            + ("" if self.judged == self.draws else f" of {self.judged}")
            + (", one training seed" if self.seeds == 1 else "")
        )

    def kept(self, what: str = "redraws") -> str:
        """``"<share> of <what>"``, naming how many of them could judge it where not all could, and the
        training seeds where they are one (episodes alone) or two."""
        if self.judged == self.draws:
            text = f"{self.share:.0%} of {what}"
        else:
            text = f"{self.share:.0%} of the {self.judged} of {self.draws} {what} that can judge it"
        if self.seeds == 1 and what == "redraws":
            return text + "; one training seed: its episodes' noise only"
        return text + ("; 2 training seeds" if self.seeds == 2 else "")


def _paired_mean(reference: _Stat, entry: _Stat) -> float | None:
    """``reference``'s mean (a clean entry) over the attacked policies behind ``entry``'s values — the
    first policy of each of its ``seeds`` — each weighted as often as the entry holds it, so that a clean
    success and the attacked one beside it average the same policies alike (a seed below the clean floor is
    in the clean column but not attacked; in a redraw, a policy counts as often as it was drawn). Its whole
    mean where either does not know its seeds, or none of ``entry``'s policies is in it; ``None`` for an
    empty ``reference``."""
    if not reference.values:
        return None
    if not (reference.seeds and entry.seeds):
        return reference.mean
    # each policy weighted as in the entry: a grey-box entry holds a target once per other seed drawn
    want = collections.Counter(policies[0] for policies in entry.seeds)
    have = collections.Counter(policies[0] for policies in reference.seeds)
    weights = [want[p[0]] / have[p[0]] for p in reference.seeds]
    total = sum(weights)
    return sum(w * v for w, v in zip(weights, reference.values)) / total if total else reference.mean


def _seed_rates(rng, mean: float, var: float, n: int):
    """``n`` training seeds' success rates drawn around a published ``mean`` with variance ``var`` over
    seeds: from the beta distribution of that mean and variance, which stays in [0, 1] without moving the
    mean (a normal draw clipped to [0, 1] would pull a mean near 0 or 1 inwards); where ``var`` is as large
    as a rate in [0, 1] allows (``mean · (1 − mean)``) or larger, from its limit, each seed 0 or 1.

    >>> import numpy as np
    >>> rates = _seed_rates(np.random.default_rng(0), 0.95, 0.1**2, 100_000)
    >>> round(float(rates.mean()), 3), round(float(rates.std()), 3), float(rates.min()) >= 0.0
    (0.95, 0.1, True)
    >>> _seed_rates(np.random.default_rng(0), 1.0, 0.0, 3).tolist()
    [1.0, 1.0, 1.0]
    """
    import numpy as np

    mean = min(1.0, max(0.0, float(mean)))
    if var <= 0 or mean in (0.0, 1.0):
        return np.full(n, mean)
    if var >= mean * (1 - mean):
        return rng.binomial(1, mean, n).astype(float)
    k = mean * (1 - mean) / var - 1
    return rng.beta(mean * k, (1 - mean) * k, n)


def _redrawn(rng, *tables: dict, seeds: bool = True, lost: set | None = None) -> list[dict]:
    """``tables`` (entries keyed by task first) drawn again, hierarchically: first the training seeds, then
    the episodes within each drawn policy.

    Training seeds (``seeds``; where an entry knows them): per (task, algorithm), its seeds are drawn with
    replacement — multinomial counts over the seeds any entry of any table has for it, the same counts in
    every cell, so that an algorithm's clean, random and attacked entries move together — and each value of
    an entry counts as often as the product of its policies' counts (a transferred UAP's value depends on its
    source's seed and its target's). A complete entry that a draw leaves no value (a grey-box entry whose
    seeds were all drawn alike has no pair of different seeds left; a one-seed ε sweep whose seed was not
    drawn) is left empty, and ``(the index of its table, its key)`` is added to ``lost``: the verdicts that
    read that entry are not judged on this draw (:func:`~torchrl_uap.study.report.verdicts._stability`).

    Episodes, within each drawn copy of a policy: where they are stored, a bootstrap over the task's test
    seeds — one Poisson(1) weight per (task, attacked policy, its copy, test seed), shared by every cell of
    every table that ran that policy on that seed (its clean, random and attacked cells, and a transferred
    UAP's, stay paired on the same initial conditions) and drawn afresh for each copy of a policy drawn twice
    and for another policy; where only their number is known, binomial at the value's rate (a mean over
    seeds known by its std, the paper's: each seed's rate drawn first, :func:`_seed_rates`); values without
    episodes kept. A redrawn entry is complete where the entry was."""
    universe: dict[tuple[str, str], set[int]] = {}
    for stats in tables:
        for k, s in stats.items():
            for policies in s.seeds or ():
                for algo, seed in policies:
                    universe.setdefault((k[0], algo), set()).add(seed)
    counts: dict[tuple[str, str, int], int] = {}

    def times(task: str, policies) -> tuple[int, int]:  # its attacked policy's count, the others' product
        if not (seeds and policies):
            return 1, 1
        own, *others = (counts[(task, algo, seed)] for algo, seed in policies)
        return own, math.prod(others)

    if seeds:
        for (task, algo), pool in universe.items():
            pool = sorted(pool)
            for seed, c in zip(pool, rng.multinomial(len(pool), [1.0 / len(pool)] * len(pool))):
                counts[(task, algo, seed)] = int(c)

    weights: dict[tuple, int] = {}

    def again(
        task: str, policy, copy: int, value: float, episodes: dict[int, float] | int | None, spread=None
    ) -> float:
        if episodes is None:
            return value
        if not isinstance(episodes, dict):
            if spread is not None:  # a mean over n seeds of this std: each seed's rate, then its episodes
                n, std = spread
                each = max(1, episodes // max(1, n))
                # the std over seeds holds each seed's episode noise too, which the episodes' draw adds
                rates = _seed_rates(rng, value, max(0.0, std**2 - value * (1 - value) / each), max(1, n))
                return sum(rng.binomial(each, float(r)) for r in rates) / (each * len(rates))
            return rng.binomial(episodes, value) / episodes
        for seed in episodes:
            if (task, policy, copy, seed) not in weights:
                weights[(task, policy, copy, seed)] = int(rng.poisson(1.0))
        w = {seed: weights[(task, policy, copy, seed)] for seed in episodes}
        total = sum(w.values())
        return sum(w[seed] * success for seed, success in episodes.items()) / total if total else value

    def entry(key: tuple, s: _Stat, table: int) -> _Stat:
        task = key[0]
        if not s.episodes and not (seeds and s.seeds):
            return s
        episodes = s.episodes or [None] * len(s.values)
        policies = s.seeds or [None] * len(s.values)
        counted = [times(task, p) for p in policies]
        if s.values and not any(own * others for own, others in counted):  # nothing of it drawn
            if s.complete and lost is not None:
                lost.add((table, key))
            return _Stat([], s.expected, [] if s.episodes else None, [] if s.seeds else None)
        drawn, kept_episodes, kept_seeds = [], [], []
        for v, e, p, (own, others) in zip(s.values, episodes, policies, counted):
            for copy in range(own):
                value = again(task, p[0] if p else None, copy, v, e, s.spread)
                drawn += [value] * others
                kept_episodes += [e] * others
                kept_seeds += [p] * others
        return _Stat(
            drawn,
            len(drawn) if s.complete else s.expected + len(drawn) - len(s.values),
            kept_episodes if s.episodes else None,
            kept_seeds if s.seeds else None,
            s.spread,
        )

    return [{k: entry(k, s, i) for k, s in stats.items()} for i, stats in enumerate(tables)]
