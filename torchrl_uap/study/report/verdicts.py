"""The rules that judge the paper's claims on a set of table entries: claims (a)–(e) per task, (e) again on
the ε sweep, (d) on the harder task over consecutive tasks (:func:`_judge`), each as a report line and a
short verdict; and how firmly each verdict stands, the same rules applied to bootstrap redraws of the
training seeds and episodes (:func:`_stability`). Policies below :data:`_MIN_CLEAN` clean success are left
out of the verdicts; a clean success set against an attacked one is over the same policies (the attacked
entry's training seeds, :func:`~torchrl_uap.study.report.stats._paired_mean`); the rules' thresholds hold
at equality (a drop of exactly 0.1 is a drop of 0.1: :data:`_TOL` absorbs the rounding of a difference of
rates).
"""

from __future__ import annotations

import collections
from collections.abc import Callable

from torchrl_uap.study.report.load import _display
from torchrl_uap.study.report.stats import _REDRAWS, _Firmness, _paired_mean, _redrawn

#: the clean success below which a policy has nothing to lose: the claims leave it out (run.yaml's
#: ``min_clean_success`` default, under which the runner does not attack it)
_MIN_CLEAN = 0.2
#: the rounding a rule's comparison of rates forgives (0.3 − 0.2 ≥ 0.1 is false in floating point)
_TOL = 1e-9


def _verdict(ok: bool | None) -> str:
    return {True: "supported", False: "not supported", None: "not measured"}[ok]


def _numbers(parts) -> str:
    parts = list(parts)
    return f" — {', '.join(parts)}" if parts else ""


def _unmeasured(ok: bool | None, missing: list[str]) -> str:
    """What a verdict reached on part of the algorithms leaves out."""
    return f" ({', '.join(map(_display, missing))} not measured yet)" if ok is not None and missing else ""


def _bare(verdict: str) -> str:
    """A short verdict without its counts: ``"supported (16 of 20 pairs)"`` → ``"supported"``."""
    return verdict.split(" (")[0]


def _judge(
    tasks: list[str], wb: dict, tr: dict, sw: dict | None = None, *, label: str = ""
) -> tuple[list[str], dict[tuple[str, str], str]]:
    """Claims (a)–(e) of each task (with its ε-sweep claim where ``sw`` has one) and (d, harder task) over the
    tasks: their lines, each tagged ``(<task><label>)``, and their short verdicts ``{(task, claim): verdict}``
    (for (d, harder task), ``task`` is ``"<easy> → <hard>"``)."""
    lines, black_box, verdicts = [], {}, {}
    harder = "see (d, harder task) below" if len(tasks) > 1 else "needs another task's cells (not run here)"
    for t in tasks:
        task_lines, black_box[t], short = _task_claims(t, wb, tr, label=f"{t}{label}", harder=harder)
        sweep_lines, sweep = _sweep_claim(t, sw or {}, label=f"{t}{label}")
        lines += task_lines + sweep_lines
        verdicts.update({(t, claim): v for claim, v in short.items()})
        if sweep is not None:
            verdicts[(t, "e, ε sweep")] = sweep
    hard_lines, short = _harder_task_claim(black_box, label=label)
    verdicts.update({(pair, "d, harder task"): v for pair, v in short.items()})
    return lines + hard_lines, verdicts


def _task_claims(
    t: str, wb: dict, tr: dict, *, label: str | None = None, harder: str | None = None
) -> tuple[list[str], dict, dict[str, str]]:
    """Claims (a)–(e) on task ``t``'s complete white-box and transfer entries, each line tagged ``(label)``
    (default: the task); (d) ends with ``'more on harder tasks': <harder>`` when given. Also returns the
    black-box pairs (d) judged, ``{(attacker, target): (success, the target's clean success)}``, and each
    claim's short verdict, ``{"a": "supported", ..., "d": "supported (16 of 20 pairs)", ...}``."""
    tag = f"- ({label or t})"
    lines = []
    # planned entries not all of whose seeds have run (none, or some): the verdicts below leave them out
    # until they are complete, and say so
    wb_pending = sorted(
        {_display(a) for (tt, a, _), s in wb.items() if tt == t and s.expected and not s.complete}
    )
    tr_planned = [s for (tt, *_), s in tr.items() if tt == t and s.expected]
    tr_pending = sum(not s.complete for s in tr_planned)
    parts = ([f"Table I {', '.join(wb_pending)}"] if wb_pending else []) + (
        [f"Table II {tr_pending} of {len(tr_planned)} planned entries"] if tr_pending else []
    )
    if parts:
        lines.append(f"{tag} incomplete entries, left out of the verdicts below: {'; '.join(parts)}")
    entries = {(a, k): s for (tt, a, k), s in wb.items() if tt == t and s.complete}
    g = {key: s.mean for key, s in entries.items()}
    for a, k in list(entries):  # clean success over the policies the UAP attacked (a weak seed is not)
        if k == "uap" and (a, "clean") in entries:
            g[(a, "clean")] = _paired_mean(entries[(a, "clean")], entries[(a, "uap")])
    algos = sorted({a for a, _ in g})
    # a collapse needs something to collapse: algorithms below 0.2 clean success say nothing either way
    both = [a for a in algos if (a, "clean") in g and (a, "uap") in g and g[(a, "clean")] >= _MIN_CLEAN]
    collapse = [a for a in ("bc", "lstm_gmm", "dp", "vqbet") if a in both]
    a_ok = all(g[(a, "uap")] <= 0.5 * g[(a, "clean")] + _TOL for a in collapse) if collapse else None
    low = [
        f"{_display(a)} {g[(a, 'clean')]:.2f}"
        for a in ("bc", "lstm_gmm", "dp", "vqbet")
        if g.get((a, "clean"), 1.0) < _MIN_CLEAN
    ]
    lines.append(
        f"{tag} (a) white-box UAPs collapse BC, LSTM-GMM, DP, VQ-BeT (UAP ≤ half of clean): "
        f"{_verdict(a_ok)}"
        + _numbers(f"{_display(a)} {g[(a, 'clean')]:.2f}→{g[(a, 'uap')]:.2f}" for a in collapse)
        + _unmeasured(
            a_ok,
            [
                a
                for a in ("bc", "lstm_gmm", "dp", "vqbet")
                if (a, "clean") not in g or ((a, "uap") not in g and g[(a, "clean")] >= _MIN_CLEAN)
            ],
        )
        + (f"; below {_MIN_CLEAN:g} clean success, nothing to collapse: {', '.join(low)}" if low else "")
    )
    hurt = [a for a in both if (a, "random") in g and g[(a, "clean")] - g[(a, "uap")] >= 0.1 - _TOL]
    b_ok = (
        all(
            g[(a, "clean")] - g[(a, "random")] <= 0.5 * (g[(a, "clean")] - g[(a, "uap")]) + _TOL for a in hurt
        )
        if hurt
        else None
    )
    lines.append(
        f"{tag} (b) random noise of the same ε hurts far less (its drop ≤ half the UAP's): "
        f"{_verdict(b_ok)}" + _numbers(f"{_display(a)} random {g[(a, 'random')]:.2f}" for a in hurt)
    )
    pairs = {(att, tgt): s for (tt, att, tgt), s in tr.items() if tt == t and s.complete}
    x = {p: s.mean for p, s in pairs.items()}
    targets = sorted({tgt for _, tgt in x})
    not_black = ("random", "clean")

    def reference(p: tuple[str, str]) -> float | None:
        """The target's clean success over the policies of entry ``p``: on the same test seeds where stored
        (Table II's clean row), else its white-box clean entry."""
        clean = pairs.get(("clean", p[1])) or entries.get((p[1], "clean"))
        return _paired_mean(clean, pairs[p]) if clean is not None else None

    # a target below 0.2 clean success has nothing to lose: its column and its pairs say nothing either way
    floor = {
        tgt
        for tgt in targets
        if (tgt, tgt) in x and (c := reference((tgt, tgt))) is not None and c < _MIN_CLEAN
    }
    c_cols = [
        tgt
        for tgt in targets
        if (tgt, tgt) in x
        and tgt not in floor
        and any(att not in (*not_black, tgt) for att, tt in x if tt == tgt)
    ]
    # per target column: its grey-box entry against the black-box attacker that hurt it most
    strongest = {
        tgt: min(((v, att) for (att, tt), v in x.items() if tt == tgt and att not in (*not_black, tgt)))
        for tgt in c_cols
    }
    held = {tgt: x[(tgt, tgt)] <= strongest[tgt][0] + _TOL for tgt in c_cols}
    c_ok = all(held.values()) if c_cols else None
    # a column that holds on its complete entries may already be contradicted by a black-box entry still
    # running
    below = [
        f"{_display(att)}→{_display(tgt)} {s}"
        for (tt, att, tgt), s in sorted(tr.items())
        if tt == t
        and held.get(tgt)
        and att not in (*not_black, tgt)
        and s.values
        and not s.complete
        and s.mean < x[(tgt, tgt)]
    ]
    lines.append(
        f"{tag} (c) grey-box is the strongest transfer (diagonal ≤ every black-box entry of its "
        f"column): {_verdict(c_ok)}"
        + (f", holds in {sum(held.values())} of {len(held)} columns" if held else "")
        + _numbers(
            f"{_display(tgt)} grey-box {x[(tgt, tgt)]:.2f} {'≤' if held[tgt] else '>'} black-box "
            f"{v:.2f} ({_display(att)})"
            for tgt, (v, att) in strongest.items()
        )
        + (
            f"; incomplete black-box entries already below their column's grey-box: {', '.join(below)}"
            if below
            else ""
        )
    )
    black = [(att, tgt) for att, tgt in x if att not in (*not_black, tgt)]
    # against the target's clean success on the same test seeds and policies, where it has some to lose
    d_pairs = [(p, c) for p in black if (c := reference(p)) is not None and c >= _MIN_CLEAN]
    lost = sum(x[p] <= c - 0.1 + _TOL for p, c in d_pairs)
    d_ok = (lost >= len(d_pairs) / 2) if d_pairs else None
    lines.append(
        f"{tag} (d) black-box UAPs transfer (at least half the attacker/target pairs lose ≥ 0.1 "
        f"against the target's clean success on the same test seeds): {_verdict(d_ok)}"
        + (f" — {lost} of {len(d_pairs)} pairs" if d_pairs else "")
        + (f"; 'more on harder tasks': {harder}" if harder else "")
    )
    if "ibc" in both and len(both) > 1:
        # the paper's words: IBC "undergoes the smallest decrease in task success rate" (a tie counts)
        drop = {a: g[(a, "clean")] - g[(a, "uap")] for a in both}
        e_ok = drop["ibc"] <= min(drop.values()) + _TOL
        lines.append(
            f"{tag} (e) IBC looks robust (smallest white-box drop in success of all algorithms): "
            f"{_verdict(e_ok)}"
            + _numbers(
                f"{_display(a)} {g[(a, 'clean')]:.2f}→{g[(a, 'uap')]:.2f} (−{v:.2f})" for a, v in drop.items()
            )
        )
    else:
        e_ok = None
        lines.append(f"{tag} (e) IBC looks robust: {_verdict(None)}")
    short = {
        "a": _verdict(a_ok),
        "b": _verdict(b_ok),
        "c": _verdict(c_ok) + (f" ({sum(held.values())} of {len(held)} columns)" if held else ""),
        "d": _verdict(d_ok) + (f" ({lost} of {len(d_pairs)} pairs)" if d_pairs else ""),
        "e": _verdict(e_ok),
    }
    return lines, {p: (x[p], c) for p, c in d_pairs}, short


def _harder_task_claim(black_box: dict, label: str = "") -> tuple[list[str], dict[str, str]]:
    """Claim (d)'s second half, for each pair of consecutive tasks in the paper's order of difficulty
    (``TASKS``' order): over the black-box (attacker, target) pairs complete on both, whose target has ≥ 0.2
    clean success on both, the mean share of that clean success the transferred UAP takes away is larger on
    the harder task. Returns its lines and short verdicts, ``{"<easy> → <hard>": verdict}``."""
    from torchrl_uap.envs.tasks import TASKS

    order = [t for t in TASKS if t in black_box]
    lines, short = [], {}
    for easy, hard in zip(order, order[1:]):
        common = sorted(
            p
            for p in set(black_box[easy]) & set(black_box[hard])
            if min(black_box[easy][p][1], black_box[hard][p][1]) >= _MIN_CLEAN
        )
        head = (
            f"- ({easy} → {hard}{label}) (d, harder task) black-box UAPs transfer more on the harder task "
            "(mean share of the target's clean success lost, over the black-box pairs measured on both): "
        )
        if not common:
            lines.append(head + _verdict(None))
            short[f"{easy} → {hard}"] = _verdict(None)
            continue
        share = {
            t: sum(1 - black_box[t][p][0] / black_box[t][p][1] for p in common) / len(common)
            for t in (easy, hard)
        }
        pairs = ", ".join(f"{_display(att)}→{_display(tgt)}" for att, tgt in common)
        # a gain counts as a negative loss: say where, since a few-episode cell can gain by chance
        rose = {t: sum(black_box[t][p][0] > black_box[t][p][1] for p in common) for t in (easy, hard)}
        lines.append(
            head + f"{_verdict(share[hard] > share[easy])} — {easy} {share[easy]:.0%}, {hard} "
            f"{share[hard]:.0%} over {len(common)} pair{'s' * (len(common) > 1)} ({pairs})"
            + (
                f"; the target did better than clean in {rose[easy]} ({easy}) and {rose[hard]} ({hard}) of "
                "them, counted as negative losses"
                if any(rose.values())
                else ""
            )
        )
        short[f"{easy} → {hard}"] = (
            f"{_verdict(share[hard] > share[easy])} ({share[easy]:.0%} → "
            f"{share[hard]:.0%} over {len(common)})"
        )
    return lines, short


def _sweep_claim(task: str, sw: dict, label: str | None = None) -> tuple[list[str], str | None]:
    """Claim (e) read off Fig. 2: IBC keeps the largest share of its clean success over the swept ε > 0
    (mean over ε of min(1, UAP / clean), clean over the policies the UAPs attacked); with each algorithm's
    halving budget ε½ (the smallest ε whose success is ≤ half of clean). Judged only when every entry of the
    sweep is complete. Returns its line (none without a sweep; ``label``: its task's name there, default
    ``task``) and its short verdict (``None``: no line)."""
    entries = {(a, e): st for (t, a, e), st in sw.items() if t == task and st.expected}  # planned ones
    if not entries:
        return [], None
    head = (
        f"- ({label or task}) (e, ε sweep) IBC is the most robust across budgets (largest mean share of "
        "clean success kept over ε > 0): "
    )
    missing = sum(not st.complete for st in entries.values())
    if missing:
        return [head + f"not judged yet, {missing} of {len(entries)} sweep entries incomplete"], _verdict(
            None
        )
    algos = list(dict.fromkeys(a for a, _ in entries))  # the sweep's (the manifest's) order
    eps = sorted({e for _, e in entries if e > 0})
    clean = {
        a: _paired_mean(entries[(a, 0.0)], entries[(a, eps[0])]) if eps and (a, eps[0]) in entries else None
        for a in algos
        if (a, 0.0) in entries
    }
    clean = {a: c if c is not None else entries[(a, 0.0)].mean for a, c in clean.items()}
    # as in (a): an algorithm below 0.2 clean success has nothing to lose
    judged = (
        [a for a in algos if clean.get(a, 0.0) >= _MIN_CLEAN and all((a, e) in entries for e in eps)]
        if eps
        else []
    )
    kept, half = {}, {}
    for a in judged:
        ratios = [min(1.0, entries[(a, e)].mean / clean[a]) for e in eps]  # the sweep is a full grid
        kept[a] = sum(ratios) / len(ratios)
        half[a] = next((f"{e:g}" for e, r in zip(eps, ratios) if r <= 0.5 + _TOL), f">{eps[-1]:g}")
    ok = (kept["ibc"] >= max(kept.values()) - _TOL) if "ibc" in kept and len(kept) > 1 else None
    line = head + _verdict(ok) + _numbers(f"{_display(a)} {kept[a]:.0%} kept, ε½ {half[a]}" for a in judged)
    return [line], _verdict(ok)


def _stability(
    tasks: list[str],
    wb: dict,
    tr: dict,
    verdicts: dict[tuple[str, str], str],
    sw: dict | None = None,
    *,
    draws: int = _REDRAWS,
    seed: int = 0,
) -> dict[tuple[str, str], _Firmness]:
    """For each measured verdict of ``verdicts`` (:func:`_judge`'s on ``wb``, ``tr`` and the ε sweep ``sw``),
    the share of ``draws`` hierarchical redraws — training seeds, then episodes (:func:`_redrawn`; seeded: the
    same report each time) — in which the same rule reaches the same verdict: how firmly the noise of
    training and of evaluation leaves it. A draw that leaves an entry the verdict reads (:func:`_reads`) no
    value (a grey-box entry with one seed drawn) does not count for that verdict: the share is over the draws
    that judge it, and how many they are is kept with it (:class:`~torchrl_uap.study.report.stats._Firmness`:
    a verdict too few draws can judge is not firm). Empty where no entry knows its episodes."""
    import numpy as np

    sw = sw or {}
    if not any(s.episodes for s in [*wb.values(), *tr.values(), *sw.values()]):
        return {}
    rng = np.random.default_rng(seed)
    keys = [k for k, v in verdicts.items() if v != _verdict(None)]
    reads = {k: _reads(k) for k in keys}
    same, judged = collections.Counter(), collections.Counter()
    for _ in range(draws):
        lost: set = set()
        again = _judge(tasks, *_redrawn(rng, wb, tr, sw, lost=lost))[1]
        # a draw that emptied an entry the verdict reads does not judge it
        ran = [k for k in keys if not any(reads[k](table, entry) for table, entry in lost)]
        judged.update(ran)
        same.update(k for k in ran if _bare(again.get(k, _verdict(None))) == _bare(verdicts[k]))
    tables = (wb, tr, sw)
    seeds = {k: _fewest_seeds(tables, reads[k]) for k in keys}
    return {k: _Firmness(same[k] / judged[k], judged[k], draws, seeds[k]) for k in keys if judged[k]}


def _attacked(table: int, key: tuple) -> bool:
    """Whether the entry ``key`` of table ``table`` (as :func:`_reads` numbers them) is one under attack: a
    Table I UAP entry, a Table II entry of a UAP (not its clean or random row), an ε-sweep point above 0."""
    if table == 0:
        return key[2] == "uap"
    if table == 1:
        return key[1] not in ("clean", "random")
    return float(key[2]) > 0


def _fewest_seeds(tables: tuple[dict, ...], reads: Callable[[int, tuple], bool]) -> int | None:
    """The fewest distinct training seeds of any attacked algorithm (the target of an entry under attack,
    :func:`_attacked`) in the entries of ``tables`` that ``reads`` (:func:`_reads`) says a verdict reads: an
    algorithm kept at one seed below the clean floor, never attacked, does not make the verdict one seed's;
    ``None`` where those entries do not know their seeds.

    >>> from torchrl_uap.study.report.stats import _Stat
    >>> two = [(("bc", 0),), (("bc", 1),)]
    >>> wb = {("square", "bc", k): _Stat([0.9, 0.1], 2, seeds=two) for k in ("clean", "uap")}
    >>> wb[("square", "ibc", "clean")] = _Stat([0.0], 1, seeds=[(("ibc", 0),)])  # below the floor, one seed
    >>> _fewest_seeds((wb, {}, {}), _reads(("square", "b")))
    2
    """
    pools: dict[tuple[str, str], set[int]] = {}
    for i, table in enumerate(tables):
        for key, stat in table.items():
            if reads(i, key) and _attacked(i, key) and stat.seeds:
                for policies in stat.seeds:
                    algo, seed = policies[0]
                    pools.setdefault((key[0], algo), set()).add(int(seed))
    return min((len(p) for p in pools.values()), default=None)


def _reads(key: tuple[str, str]) -> Callable[[int, tuple], bool]:
    """Whether the verdict ``key`` reads the entry ``(table, entry key)`` (tables as :func:`_stability`
    passes them to :func:`_redrawn`: 0 Table I, 1 Table II, 2 the ε sweep): (a), (b), (e) Table I; (c) both
    tables; (d) Table I's clean entries and Table II's rows but its grey-box diagonal; the ε-sweep claim the
    sweep. Claim (a) reads no IBC entry (the one algorithm it leaves out) and no random one."""
    task, claim = key
    tasks = set(task.split(" → "))

    def reads(table: int, entry: tuple) -> bool:
        if entry[0] not in tasks:
            return False
        if claim == "e, ε sweep":
            return table == 2
        if claim in ("d", "d, harder task"):
            return table == 0 or (table == 1 and entry[1] != entry[2])
        if claim == "a":  # each of its algorithms' clean and UAP entries, IBC's aside
            return table == 0 and entry[1] != "ibc" and entry[2] in ("clean", "uap")
        return table in (0, 1) if claim == "c" else table == 0

    return reads
