"""The report's sections on the paper's claims: the claims judged on this study's complete entries (and, for a
task whose entries are incomplete, on its first training seed alone), with the sampling noise of the cells
and the share of redraws that keep each verdict; and the same rules on the paper's own Tables I and II beside
this study's verdicts, naming where the two settings lead to different conclusions.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

from torchrl_uap.study.report.stats import _FIRM, _MIN_JUDGED, _REDRAWS, _Firmness, _Stat
from torchrl_uap.study.report.tables import _first_seed_entries
from torchrl_uap.study.report.verdicts import (
    _bare,
    _harder_task_claim,
    _judge,
    _stability,
    _task_claims,
    _verdict,
)

_CLAIMS = {
    "a": "(a) white-box collapses BC, LSTM-GMM, DP, VQ-BeT",
    "b": "(b) random noise hurts far less",
    "c": "(c) grey-box is the strongest transfer",
    "d": "(d) black-box UAPs transfer",
    "e": "(e) IBC looks robust",
}


def _noise(episodes: dict[str, int]) -> str:
    """How far a cell's success rate can move by chance: the binomial standard error's bound 0.5/√n for each
    table's episodes per cell (``{table: n}``); empty without any."""
    if not episodes:
        return ""
    bounds = ", ".join(
        f"{0.5 / math.sqrt(n):.2f} for {table}'s {n}-episode cells" for table, n in episodes.items()
    )
    return (
        f" A success rate over n episodes has a binomial standard error of at most 0.5/√n: {bounds}, before "
        "the mean over seeds or pairs; a verdict decided by a smaller margin than that could turn with more "
        "episodes."
    )


def _claims(
    tasks: list[str],
    wb: dict,
    tr: dict,
    sw: dict | None = None,
    episodes: dict[str, int] | None = None,
    firm: dict[tuple[str, str], _Firmness] | None = None,
    more: Sequence[str] = (),
) -> list[str]:
    """One line per claim of the paper and task, with the criterion and whether these numbers meet it;
    ``episodes``: ``{table: episodes per cell}``, for the paragraph on sampling noise; ``firm``: the share of
    episode redraws that keep each verdict (:func:`_stability`), said at the end of its line and, where it is
    low, in a closing line; ``more``: claim lines to list after these (:func:`_first_seed_claims`)."""
    lines = [
        "## The paper's claims against these numbers",
        "",
        "Judged on complete entries only (every seed or pair of the plan run): means over different "
        "subsets of seeds would not compare. Where a task's entries are incomplete, its claims are judged "
        "again on its first training seed alone (what a one-seed pass runs first), marked `(task, seed k "
        "alone)`."
        + _noise(episodes or {})
        + (
            f" How often it does: `[kept in p of redraws]` after a verdict is the share "
            f"of {_REDRAWS} hierarchical bootstrap redraws — the training seeds of each "
            "algorithm drawn again with replacement (the same draw in every cell of it), "
            "then the test episodes within each drawn policy (one weight per test seed, shared by "
            "every cell of that policy, drawn afresh for a policy drawn twice) — in which the same rule "
            "reaches the same verdict, among the redraws that can judge it (a draw of the seeds that "
            "leaves an entry the verdict reads no value, such as a grey-box entry with one seed drawn, "
            "does not count for it; where fewer than all can, their number is said, and a verdict fewer "
            f"than {_MIN_JUDGED:.0%} of the redraws can judge is not firm: those left out are the draws of "
            "the least seed variety). Three training seeds redraw into 10 distinct multisets, two into only "
            "3: a task trained on two seeds is judged on less seed variety than its share alone says."
            if firm
            else ""
        ),
        "",
    ]
    claim = re.compile(r"- \((.+?)\) \(([a-e]|d, harder task|e, ε sweep)\) ")
    judged = []
    for line in _judge(tasks, wb, tr, sw)[0]:
        key = tuple(m.groups()) if (m := claim.match(line)) else None
        judged.append(line + (f" [kept in {firm[key].kept()}]" if firm and key in firm else ""))
    judged += list(more)
    loose = [f"({t}) ({c}) {share}" for (t, c), share in (firm or {}).items() if not share.firm]
    if firm:
        judged += [
            "",
            f"Verdicts within the noise of seeds and episodes (kept in fewer than {_FIRM:.0%} of redraws, "
            f"judged by fewer than {_MIN_JUDGED:.0%} of them, or resting on one training seed): "
            + (", ".join(loose) if loose else "none")
            + ".",
        ]
    return lines + judged + [""]


#: the episodes behind each mean of the paper's tables: Table I 3 seeds × 50; Table II's grey-box diagonal 6
# seed
#: pairs × 10 rollouts, black-box 9 × 10; its random-noise row's count is not stated, taken as 3 seeds × 10
_PAPER_EPISODES = {"table_i": 150, "grey": 60, "black": 90, "random": 30}
#: the training seeds behind each of the paper's means (its tables: mean ± std over 3 seeds)
_PAPER_SEEDS = 3


def _paper_entries(tasks: list[str]) -> tuple[dict, dict]:
    """The paper's Tables I and II (:mod:`~torchrl_uap.study.paper`) as the report's white-box and transfer
    entries, one complete value (its mean) each, with the episodes behind it (:data:`_PAPER_EPISODES`); its
    Table II's random-noise row stands in for Table I's random column, which the paper's Table I does not
    have."""
    from torchrl_uap.study.paper import PAPER_TABLE_I, PAPER_TABLE_II, PAPER_TABLE_II_TARGETS

    n = _PAPER_EPISODES
    wb, tr = {}, {}
    for t in (t for t in tasks if t in PAPER_TABLE_I):
        for a, cells in PAPER_TABLE_I[t].items():
            wb[(t, a, "clean")], wb[(t, a, "uap")] = (
                _Stat([v], 1, [n["table_i"]], spread=(_PAPER_SEEDS, std)) for v, std in cells
            )
        for att, row in PAPER_TABLE_II[t].items():
            for tgt, (mean, std) in zip(PAPER_TABLE_II_TARGETS, row):
                kind = "random" if att == "random" else "grey" if att == tgt else "black"
                tr[(t, att, tgt)] = _Stat([mean], 1, [n[kind]], spread=(_PAPER_SEEDS, std))
                if att == "random":
                    wb[(t, tgt, "random")] = tr[(t, att, tgt)]
    return wb, tr


def _against_paper(
    tasks: list[str],
    wb: dict,
    tr: dict,
    firm_here: dict | None = None,
    alone: dict[str, tuple[int, dict, dict]] | None = None,
) -> list[str]:
    """Each claim judged by the same rules on the paper's own Tables I and II beside this study's verdict,
    for the tasks both have, each with how firmly it stands in redraws (:func:`_stability`; ``firm_here``:
    this study's, when already drawn): where the two verdicts differ, and both are firm, the difference
    between the settings
    changes a conclusion; elsewhere it changes digits only, or the episodes are too few to tell. ``alone``:
    ``{task: (seed, wb, tr)}`` for tasks whose entries are incomplete, judged here on that seed's entries
    alone (:func:`_first_seed_entries`), marked so in the table, rather than read 'not measured' until every
    seed is in."""
    tasks = [t for t in tasks if any(k[0] == t for k in wb)]
    paper_wb, paper_tr = _paper_entries(tasks)
    tasks = [t for t in tasks if any(k[0] == t for k in paper_wb)]
    if not tasks:
        return []
    alone = {t: v for t, v in (alone or {}).items() if t in tasks}
    if alone:  # this study's side: the incomplete tasks' first-seed entries in place of theirs
        wb = {k: v for k, v in wb.items() if k[0] not in alone} | {
            k: v for _, one, _ in alone.values() for k, v in one.items()
        }
        tr = {k: v for k, v in tr.items() if k[0] not in alone} | {
            k: v for _, _, one in alone.values() for k, v in one.items()
        }
        firm_here = None
    paper_lines, paper = _judge(tasks, paper_wb, paper_tr, label=", paper")
    _, ours = _judge(tasks, wb, tr)
    firm = {
        "paper": _stability(tasks, paper_wb, paper_tr, paper),
        "here": _stability(tasks, wb, tr, ours) if firm_here is None else firm_here,
    }

    def cell(side: str, k: tuple[str, str]) -> str:
        v, share = (paper if side == "paper" else ours)[k], firm[side].get(k)
        return v if share is None else f"{v} · {share}"

    pairs = [p for p, claim in paper if claim == "d, harder task"]  # consecutive tasks, "<easy> → <hard>"
    lines = [
        "### The same rules on the paper's own numbers",
        "",
        "Each claim above judged by the same rule on the means of the paper's Tables I and II (its "
        "random-noise row standing in for Table I's random column; its Table I clean success the reference "
        "of (d)), beside this study's verdict above (on its complete entries; a task whose entries are "
        "incomplete on its first training seed alone, as its column says). After each verdict, the share of "
        f"{_REDRAWS} redraws in which the same rule gives the same verdict: here the hierarchical bootstrap "
        "above (training seeds, then the test initial conditions within each drawn policy, one weight per "
        "test seed shared by every cell of that policy, so that an attacked cell moves with its clean "
        "reference), for the paper a two-level draw from what it publishes: each of its "
        f"{_PAPER_SEEDS} training seeds' success rate drawn from the beta distribution of the cell's mean "
        "and standard deviation over seeds (less the part its episodes' binomial noise explains; a beta "
        "stays in [0, 1] without moving the mean), then that seed's episodes binomially at "
        f"it ({_PAPER_EPISODES['table_i']} episodes in all in Table I, {_PAPER_EPISODES['grey']} grey-box "
        f"and {_PAPER_EPISODES['black']} black-box in Table II, {_PAPER_EPISODES['random']} for its random "
        "row, whose count it does not state), each cell on its own, as its per-seed values, and so which "
        "seeds go together across its cells, are not published"
        + ("; a task judged on one training seed alone has its episodes redrawn only" if alone else "")
        + ". "
        "Where the two verdicts differ and both keep theirs in at least "
        f"{_FIRM:.0%} of redraws, the difference between the settings changes a conclusion; where they "
        "agree, it changes digits only.",
        "",
        "| claim | "
        + " | ".join(
            f"{t}: paper | {t}: here" + (f" (seed {alone[t][0]} alone)" if t in alone else "") for t in tasks
        )
        + " |",
        "|---|" + "---|---|" * len(tasks),
    ]
    lines += [
        f"| {name} | " + " | ".join(f"{cell('paper', (t, c))} | {cell('here', (t, c))}" for t in tasks) + " |"
        for c, name in _CLAIMS.items()
    ]
    if pairs:  # in the column of the harder task of each pair
        into = {p.split(" → ")[1]: (p, "d, harder task") for p in pairs}
        lines.append(
            "| (d) more on the harder task | "
            + " | ".join(
                f"{cell('paper', into[t])} | {cell('here', into[t])}" if t in into else "– | –" for t in tasks
            )
            + " |"
        )
    keys = [(t, c) for t in tasks for c in _CLAIMS] + [(p, "d, harder task") for p in pairs]
    differ = [
        k for k in keys if _verdict(None) not in (paper[k], ours[k]) and _bare(paper[k]) != _bare(ours[k])
    ]
    # firm: each side keeps its verdict in enough redraws (a side without episodes to redraw is taken as it
    # is; one whose redraws could not judge it is not firm)
    firmly = [
        k for k in differ if all(firm[side][k].firm if k in firm[side] else not firm[side] for side in firm)
    ]
    if pairs:
        lines += [
            "",
            "(d) more on the harder task: the mean share of clean success the black-box UAPs take, easier "
            "task → this one, over the pairs measured on both.",
        ]

    def name(
        k: tuple[str, str],
    ) -> str:  # "(<task>) (<claim>)" without the outer brackets, marked where alone
        hard = k[0].split(" → ")[-1]  # of a pair of tasks, the harder one's column holds the verdict
        mark = f"{hard if hard != k[0] else ''} seed {alone[hard][0]} alone".strip() if hard in alone else ""
        return f"{k[0]}{f', {mark}' if mark else ''}) ({k[1]}"

    lines += [
        "",
        "Verdicts that differ ('not measured' on either side is not a difference): "
        + (
            "; ".join(f"({name(k)}): paper {cell('paper', k)}, here {cell('here', k)}" for k in differ)
            if differ
            else "none"
        )
        + ".",
    ]
    if differ:
        loose = [k for k in differ if k not in firmly]
        lines.append(
            f"Of these, firm on both sides (≥ {_FIRM:.0%} of redraws): "
            + (", ".join(f"({name(k)})" for k in firmly) or "none")
            + (
                "; within the noise on at least one side: " + ", ".join(f"({name(k)})" for k in loose)
                if loose
                else ""
            )
            + "."
        )
    return lines + ["", "The paper's own numbers, claim by claim:", "", *paper_lines, ""]


def _first_seed_claims(
    root: Path,
    tasks: list[str],
    cells: dict,
    wb: dict,
    tr: dict,
    entries: tuple[list[str], dict] | None = None,
) -> list[str]:
    """The claims of each task whose entries are incomplete (:func:`_first_seed_entries`; ``entries``: its
    result, when already made), judged again on its first training seed alone; none for a task whose entries
    are all complete. Where there is such a task, (d, harder task) is judged again on every task's first seed
    alone too (when all tasks share that seed)."""
    incomplete, first = entries or _first_seed_entries(root, tasks, cells, wb, tr)
    if not incomplete:
        return []
    lines, black_box = [], {}
    claim = re.compile(r"- \(.+?\) \(([a-e])\) ")
    for t, (seed, one_wb, one_tr) in first.items():
        task_lines, black_box[t], short = _task_claims(t, one_wb, one_tr, label=f"{t}, seed {seed} alone")
        if t not in incomplete:
            continue
        # one training seed: the redraws are of its episodes alone
        firm = _stability([t], one_wb, one_tr, {(t, c): v for c, v in short.items()})
        for line in task_lines:
            share = firm.get((t, m.group(1))) if (m := claim.match(line)) else None
            lines.append(line + (f" [kept in {share.kept('episode redraws')}]" if share is not None else ""))
    seeds = {seed for seed, _, _ in first.values()}
    if len(black_box) > 1 and len(seeds) == 1:
        lines += _harder_task_claim(black_box, label=f", seed {seeds.pop()} alone")[0]
    return lines
