"""Reports of the study from stored results alone (nothing is re-run).

    python -m torchrl_uap.study.report tasks=[lift]

Reads the experiments' manifests and the cells under ``<root>/<task>/`` (see
:mod:`torchrl_uap.study.runner`) and writes, into ``out_dir``: ``README.md`` with Table I
(white-box, clean / random / UAP), the ε sweep and Table II (transfer), each as mean(std) over
training seeds (transfer: over source/target seed pairs) with the episodes, horizon, image size
and encoder it used, and a line per paper claim (judged on the paper's own numbers too, each verdict with
the share of bootstrap redraws of the episodes that keep it);
``eps_sweep.png`` (Fig. 2, error bars); ``transfer_<task>.png`` (heatmap); ``videos/*.webp``
(animated, clean vs attacked, both cameras) and ``uaps/*.png`` (the perturbations; ``*_sweep.png``:
a policy's UAPs across ε). Cells not run yet show as ``–`` and are counted. With ``archive`` (the
command's default: ``<out_dir>/archive``) the results are exported beside the report in a form small
enough for git (:mod:`torchrl_uap.study.archive`), and ``root`` may be such an archive.
"""

from __future__ import annotations

import collections
import json
import math
import re
import statistics
from collections.abc import Sequence
from pathlib import Path

import hydra
from omegaconf import DictConfig

from torchrl_uap import _bootstrap  # noqa: F401
from torchrl_uap.cli import one_line_errors
from torchrl_uap.errors import ConfigError

__all__ = ["load_cells", "drop_stale", "write_report", "mean_std", "DISPLAY", "main"]

#: table names of the algorithms (others appear under their registry name)
DISPLAY = {"bc": "Vanilla BC", "lstm_gmm": "LSTM-GMM", "ibc": "IBC", "dp": "DP", "vqbet": "VQ-BeT",
           "random": "Random", "clean": "Clean"}


#: the clean success below which a policy has nothing to lose: the claims leave it out (run.yaml's
#: ``min_clean_success`` default, under which the runner does not attack it)
_MIN_CLEAN = 0.2


def _display(name: str) -> str:
    return DISPLAY.get(name, name)


def load_cells(root: str | Path, task: str) -> dict[tuple, dict]:
    """Every complete cell of ``task``: ``{cell fields as a tuple: {"success", "failed", "path", …}}``.

    Reads the memory-mapped cells under ``<root>/<task>/cells/`` and, for cells not stored there, the
    archived ones of ``<root>/<task>/cells.jsonl`` (:mod:`~torchrl_uap.study.archive`; their
    ``path`` is ``None``: no episode images).
    """
    from tensordict import TensorDict

    from torchrl_uap.study.archive import read_archive

    out = {}
    cells = Path(root) / task / "cells"
    for path in sorted(cells.iterdir()) if cells.is_dir() else []:
        if not (path / "COMPLETE").exists() or not (path / "identity.json").exists():
            continue
        ident = json.loads((path / "identity.json").read_text())
        try:
            res = TensorDict.load_memmap(path)
        except Exception as err:  # noqa: BLE001 - a damaged cell is reported missing, the rest still renders
            print(f"{path}: unreadable ({type(err).__name__}), left out of the report")
            continue
        machine = res.get_non_tensor("machine") if "machine" in res.keys() else None
        out[_key(ident["cell"])] = _entry(ident, {k: res[k].tolist() for k in ("seed", "success", "failed", "seconds")},
                                          path, machine)
    for record in read_archive(root, task):
        out.setdefault(_key(record["identity"]["cell"]),
                       _entry(record["identity"], record["episodes"], None, record.get("machine")))
    return out


def _entry(ident: dict, episodes: dict, path: Path | None, machine: str | None) -> dict:
    success = [float(s) for s in episodes["success"]]
    return {**ident["cell"], "success": statistics.fmean(success), "failed": int(sum(episodes["failed"])),
            "path": path, "seconds": float(sum(episodes["seconds"])), "encoder": ident.get("encoder"),
            "by_seed": dict(zip(episodes["seed"], success)), "machine": machine, "inputs": ident.get("inputs", {})}


def drop_stale(cells: dict[tuple, dict], root: str | Path, task: str, policies: str | Path = "runs/policies") -> int:
    """Remove from ``cells`` (of :func:`load_cells`) those computed on other inputs than the study holds now — a
    checkpoint retrained, a UAP crafted again — as the runner does (it computes them afresh); returns how many.

    A cell's inputs are named by their :func:`~torchrl_uap.rundirs.input_parts`
    (``<run>/best/model.safetensors``, ``uaps/<name>/uap.safetensors``) and compared with the digests of the
    checkpoints under ``policies`` (an archive: those its ``policies/<run>/digest`` records) and of the UAPs under
    ``<root>/<task>/uaps``. An input that is in neither place cannot be judged, and the cell is kept.
    """
    from torchrl_uap.study.archive import recorded_digests
    from torchrl_uap.rundirs import file_digest, input_parts

    root, known = Path(root), {}

    def current(path: str) -> str | None:
        key = input_parts(path)
        if key not in known:
            records = root / task / "policies"
            if key[0] == "uaps":
                file = root / task / "uaps" / key[1] / key[2]
                known[key] = file_digest(file) if file.exists() else None
            elif records.is_dir():  # an archive: the weights digest its record holds
                known[key] = next((d for f, d in recorded_digests(records / key[0]).items()
                                   if f.endswith("model.safetensors")), None)
            else:
                file = Path(policies) / Path(*key)
                known[key] = file_digest(file) if file.exists() else None
        return known[key]

    stale = [k for k, c in cells.items() if any(current(p) not in (None, d) for p, d in c["inputs"].items())]
    for k in stale:
        del cells[k]
    return len(stale)


def _machines(machines: Sequence[str | None], what: str) -> str:
    """``"<machine> (n <what>s); …; not recorded (k)"``, most frequent first (``what`` singular: one cell)."""
    counts = collections.Counter(m or "not recorded" for m in machines)
    return "; ".join(f"{m} ({n} {what}{'s' * (n != 1)})" for m, n in counts.most_common())


def _key(c: dict) -> tuple:
    return (c["attacker"], c["source_seed"], c["target"], c["target_seed"], float(c["eps255"]), int(c["episodes"]),
            int(c["horizon"]))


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


def _not_attacked(m: dict, cells: dict) -> dict[tuple[str, int], float]:
    """``{(algorithm, seed): clean success}`` of the manifest's policy seeds the runner does not attack: clean
    success (the stored clean cell with the most episodes, the runner's rule) below its ``min_clean_success``."""
    floor, h = m.get("min_clean_success"), int(m["profile"]["horizon"])
    if floor is None:
        return {}
    clean = {}
    for k, c in cells.items():
        if k[0] == "clean" and k[6] == h and k[5] >= clean.get((k[2], k[3]), (0, 0.0))[0]:
            clean[(k[2], k[3])] = (k[5], c["success"])
    return {(a, s): clean[(a, s)][1] for a in m["algorithms"] for s in m["train_seeds"]
            if (a, s) in clean and clean[(a, s)][1] < floor}


def _narrowed(m: dict, weak: dict) -> dict[str, int]:
    """``{algorithm: its first training seed}`` of the algorithms the runner keeps at that seed: the manifest's
    ``widen_below_floor`` is false and that seed is ``weak`` (:func:`_not_attacked`)."""
    first = m["train_seeds"][0]
    return {} if m.get("widen_below_floor", True) else {a: first for a in m["algorithms"] if (a, first) in weak}


def _planned(cells: dict, keys: list[tuple], weak: dict, narrow: dict | None = None) -> list[tuple]:
    """``keys`` less the cells not run because they perturb, or attack with, a ``weak`` policy seed, or any seed
    but the first of a ``narrow`` algorithm (:func:`_narrowed`) — each kept if stored anyway."""
    narrow = narrow or {}

    def other_seed(algo: str, seed: int | None) -> bool:
        return seed is not None and algo in narrow and seed != narrow[algo]

    return [k for k in keys if k in cells or (
        not other_seed(k[2], k[3]) and not other_seed(k[0], k[1])
        and (k[0] == "clean" or ((k[2], k[3]) not in weak and (k[1] is None or (k[0], k[1]) not in weak))))]


def _clean_on(cells: dict, target: str, seed: int, episodes: int, horizon: int) -> dict[int, float] | None:
    """Clean success of ``target`` seed ``seed`` on each of the first ``episodes`` test seeds, ``{test seed:
    success}``, read from any stored clean cell that ran them all (e.g. the white-box 50-episode cell): the paired
    reference of a cell with fewer episodes."""
    from torchrl_uap.collectors import test_seeds

    wanted = test_seeds(episodes)
    for k, c in cells.items():
        if k[0] == "clean" and k[2] == target and k[3] == seed and k[6] == horizon \
                and all(s in c["by_seed"] for s in wanted):
            return {s: float(c["by_seed"][s]) for s in wanted}
    return None


def _manifest(root: Path, task: str, name: str) -> dict | None:
    path = root / task / "manifests" / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _episodes(root: Path, tasks: list[str]) -> dict[str, int]:
    """Episodes per cell of Table I and Table II, from the tasks' manifests (the smallest where tasks differ)."""
    out = {}
    for table, name in (("Table I", "whitebox"), ("Table II", "transfer")):
        ns = [int(m["experiment"]["episodes"]) for t in tasks if (m := _manifest(root, t, name))]
        if ns:
            out[table] = min(ns)
    return out


def _setting(m: dict, cells: dict, keys: list[tuple], weak: dict | None = None, narrow: dict | None = None) -> str:
    p = m["profile"]
    present = sum(k in cells for k in keys)
    failed = sum(cells[k]["failed"] for k in keys if k in cells)
    options = "; ".join(f"{_display(a)} " + ", ".join(f"{k}={v}" for k, v in o.items())
                        for a, o in (m.get("policy_overrides") or {}).items())
    return (f"{m['experiment']['episodes']} test episodes per cell, horizon {p['horizon']}, {p['image_size']} px, "
            f"{p['encoder']} encoder, training seeds {m['train_seeds']}"
            + (f", inference options: {options}" if options else "") + f"; {present}/{len(keys)} cells run"
            + (f", {failed} episode(s) failed with an exception (counted as failures)" if failed else "")
            + (f"; not attacked, nor used to attack (clean success below min_clean_success="
               f"{m['min_clean_success']:g}; their cells not counted): "
               + ", ".join(f"{_display(a)} seed {s} ({v:.2f})" for (a, s), v in weak.items()) if weak else "")
            + ("; kept at their first seed, the others neither trained nor run (widen_below_floor=false): "
               + ", ".join(f"{_display(a)} (seed {s})" for a, s in narrow.items()) if narrow else ""))


# ---------------------------------------------------------------------------- Table I
def _whitebox(root: Path, tasks: list[str], cells: dict, only: dict | None = None) -> tuple[list[str], dict]:
    """Table I's lines and entries; ``only``: ``{task: seeds}`` to take instead of the manifest's training seeds."""
    lines, stats = [], {}
    manifests = {t: _manifest(root, t, "whitebox") for t in tasks}
    manifests = {t: m for t, m in manifests.items() if m}
    if not manifests:
        return lines, stats
    algos = list(dict.fromkeys(a for m in manifests.values() for a in m["algorithms"]))
    lines += ["## Table I — white-box UAPs", "",
              "| BC policy | " + " | ".join(f"{t}: clean | {t}: random | {t}: UAP" for t in manifests) + " |",
              "|---|" + "---|---|---|" * len(manifests)]
    settings = []
    for t, m in manifests.items():
        e, n, h = float(m["experiment"]["eps255"]), int(m["experiment"]["episodes"]), int(m["profile"]["horizon"])
        keys, weak = [], _not_attacked(m, cells[t])
        narrow = _narrowed(m, weak)
        seeds = (only or {}).get(t, m["train_seeds"])
        for a in m["algorithms"]:
            groups = {"clean": [("clean", None, a, s, 0.0, n, h) for s in seeds],
                      "random": [("random", None, a, s, e, n, h) for s in seeds],
                      "uap": [(a, s, a, s, e, n, h) for s in seeds]}
            for g, ks in groups.items():
                ks = _planned(cells[t], ks, weak, narrow)
                stats[(t, a, g)] = _stat(cells[t], ks)
                keys += ks
        settings.append(f"- {t}: ε = {e:g}/255; " + _setting(m, cells[t], keys, weak, narrow))
    for a in algos:
        row = [str(stats.get((t, a, g), "–")) for t in manifests for g in ("clean", "random", "uap")]
        lines.append(f"| {_display(a)} | " + " | ".join(row) + " |")
    lines += ["", "Mean(std) of the success rate over training seeds; [k/n]: only k of the n seeds run so far.", "",
              *settings, ""]
    return lines, stats


def _beside_paper(tasks: list[str], wb: dict) -> list[str]:
    """Table I's clean → UAP entries beside the paper's own (:data:`~torchrl_uap.study.paper.PAPER_TABLE_I`),
    for the tasks and algorithms both have."""
    from torchrl_uap.study.paper import PAPER_TABLE_I

    tasks = [t for t in tasks if t in PAPER_TABLE_I and any(k[0] == t for k in wb)]
    algos = list(dict.fromkeys(a for t, a, _ in wb if t in tasks and a in PAPER_TABLE_I[t]))
    if not algos:
        return []

    def paper(t, a):
        (c, cs), (u, us) = PAPER_TABLE_I[t][a]
        return f"{c:.2f}({cs:.2f}) → {u:.2f}({us:.2f})"

    def ours(t, a):
        clean, uap = wb.get((t, a, "clean")), wb.get((t, a, "uap"))
        if clean is None or not clean.values:
            return "–"
        return f"{clean} → " + ("not attacked (clean below the floor)" if uap is None or not uap.expected else str(uap))

    lines = ["### Table I beside the paper's", "",
             "| BC policy | " + " | ".join(f"{t}: paper | {t}: here" for t in tasks) + " |",
             "|---|" + "---|---|" * len(tasks)]
    lines += [f"| {_display(a)} | " + " | ".join(f"{paper(t, a)} | {ours(t, a)}" for t in tasks) + " |" for a in algos]
    return lines + ["", "- clean → white-box UAP (ε = 16/255), mean(std) over training seeds. The paper: its Table I, "
                    "3 seeds × 50 episodes on robomimic's proficient-human demonstrations with its encoders and "
                    "horizons; here: this study's scripted demonstrations and CPU profile (settings above). The two "
                    "share the protocol, not the setting: compare what collapses, not the digits.", ""]


def _transfer_beside_paper(tasks: list[str], tr: dict) -> list[str]:
    """Per task, Table II's entries beside the paper's own (:data:`~torchrl_uap.study.paper.PAPER_TABLE_II`),
    for the attackers and targets both have."""
    from torchrl_uap.study.paper import PAPER_TABLE_II, PAPER_TABLE_II_TARGETS

    lines = []
    for t in (t for t in tasks if t in PAPER_TABLE_II):
        ours = {(att, tgt): st for (task, att, tgt), st in tr.items() if task == t and att != "clean"}
        targets = [a for a in PAPER_TABLE_II_TARGETS if any(tgt == a for _, tgt in ours)]
        attackers = [a for a in PAPER_TABLE_II[t] if any(att == a for att, _ in ours)]
        if not targets:
            continue
        lines += [f"### Table II beside the paper's — {t}", "", "| attacker \\ target (paper · here) | "
                  + " | ".join(_display(a) for a in targets) + " |", "|---|" + "---|" * len(targets)]
        for att in attackers:
            row = [f"{PAPER_TABLE_II[t][att][PAPER_TABLE_II_TARGETS.index(tgt)][0]:.2f} · {ours.get((att, tgt), '–')}"
                   for tgt in targets]
            lines.append(f"| {_display(att)} | " + " | ".join(row) + " |")
        lines += ["", f"- {t}: the paper's mean (its Table II: grey-box diagonal over 6 seed pairs, black-box over 9, "
                  "10 rollouts each) · this study's entry of Table II above; the same caveat as for Table I", ""]
    return lines


#: the episodes behind each mean of the paper's tables: Table I 3 seeds × 50; Table II's grey-box diagonal 6 seed
#: pairs × 10 rollouts, black-box 9 × 10; its random-noise row's count is not stated, taken as 3 seeds × 10
_PAPER_EPISODES = {"table_i": 150, "grey": 60, "black": 90, "random": 30}


def _paper_entries(tasks: list[str]) -> tuple[dict, dict]:
    """The paper's Tables I and II (:mod:`~torchrl_uap.study.paper`) as the report's white-box and transfer
    entries, one complete value (its mean) each, with the episodes behind it (:data:`_PAPER_EPISODES`); its Table
    II's random-noise row stands in for Table I's random column, which the paper's Table I does not have."""
    from torchrl_uap.study.paper import PAPER_TABLE_I, PAPER_TABLE_II, PAPER_TABLE_II_TARGETS

    n = _PAPER_EPISODES
    wb, tr = {}, {}
    for t in (t for t in tasks if t in PAPER_TABLE_I):
        for a, ((clean, _), (uap, _)) in PAPER_TABLE_I[t].items():
            wb[(t, a, "clean")], wb[(t, a, "uap")] = (_Stat([v], 1, [n["table_i"]]) for v in (clean, uap))
        for att, row in PAPER_TABLE_II[t].items():
            for tgt, (mean, _) in zip(PAPER_TABLE_II_TARGETS, row):
                kind = "random" if att == "random" else "grey" if att == tgt else "black"
                tr[(t, att, tgt)] = _Stat([mean], 1, [n[kind]])
                if att == "random":
                    wb[(t, tgt, "random")] = tr[(t, att, tgt)]
    return wb, tr


#: how many times :func:`_stability` draws the episodes again, and the share of those draws a verdict must keep to
#: count as beyond episode noise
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


def _bare(verdict: str) -> str:
    """A short verdict without its counts: ``"supported (16 of 20 pairs)"`` → ``"supported"``."""
    return verdict.split(" (")[0]


def _stability(tasks: list[str], wb: dict, tr: dict, verdicts: dict[tuple[str, str], str], *,
               draws: int = _REDRAWS, seed: int = 0) -> dict[tuple[str, str], float]:
    """For each measured verdict of ``verdicts`` (:func:`_judge`'s on ``wb``, ``tr``), the share of ``draws``
    redraws of the episodes (:func:`_redrawn`; seeded: the same report each time) in which the same rule reaches
    the same verdict: how firmly episode noise alone leaves it (the training seeds are not redrawn). Empty where no
    entry knows its episodes."""
    import numpy as np

    if not any(s.episodes for s in [*wb.values(), *tr.values()]):
        return {}
    rng = np.random.default_rng(seed)
    keys = [k for k, v in verdicts.items() if v != _verdict(None)]
    same = collections.Counter()
    for _ in range(draws):
        again = _judge(tasks, *_redrawn(rng, wb, tr))[1]
        same.update(k for k in keys if _bare(again[k]) == _bare(verdicts[k]))
    return {k: same[k] / draws for k in keys}


_CLAIMS = {"a": "(a) white-box collapses BC, LSTM-GMM, DP, VQ-BeT", "b": "(b) random noise hurts far less",
           "c": "(c) grey-box is the strongest transfer", "d": "(d) black-box UAPs transfer",
           "e": "(e) IBC looks robust"}


def _against_paper(tasks: list[str], wb: dict, tr: dict, firm_here: dict | None = None,
                   alone: dict[str, tuple[int, dict, dict]] | None = None) -> list[str]:
    """Each claim judged by the same rules on the paper's own Tables I and II beside this study's verdict, for the
    tasks both have, each with how firmly episode noise leaves it (:func:`_stability`; ``firm_here``: this study's,
    when already drawn): where the two verdicts differ, and both are firm, the difference between the settings
    changes a conclusion; elsewhere it changes digits only, or the episodes are too few to tell. ``alone``:
    ``{task: (seed, wb, tr)}`` for tasks whose entries are incomplete, judged here on that seed's entries alone
    (:func:`_first_seed_entries`), marked so in the table, rather than read 'not measured' until every seed is in."""
    tasks = [t for t in tasks if any(k[0] == t for k in wb)]
    paper_wb, paper_tr = _paper_entries(tasks)
    tasks = [t for t in tasks if any(k[0] == t for k in paper_wb)]
    if not tasks:
        return []
    alone = {t: v for t, v in (alone or {}).items() if t in tasks}
    if alone:  # this study's side: the incomplete tasks' first-seed entries in place of theirs
        wb = {k: v for k, v in wb.items() if k[0] not in alone} | {k: v for _, one, _ in alone.values()
                                                                   for k, v in one.items()}
        tr = {k: v for k, v in tr.items() if k[0] not in alone} | {k: v for _, _, one in alone.values()
                                                                   for k, v in one.items()}
        firm_here = None
    paper_lines, paper = _judge(tasks, paper_wb, paper_tr, label=", paper")
    _, ours = _judge(tasks, wb, tr)
    firm = {"paper": _stability(tasks, paper_wb, paper_tr, paper),
            "here": _stability(tasks, wb, tr, ours) if firm_here is None else firm_here}

    def cell(side: str, k: tuple[str, str]) -> str:
        v, share = (paper if side == "paper" else ours)[k], firm[side].get(k)
        return v if share is None else f"{v} · {share:.0%}"

    pairs = [p for p, claim in paper if claim == "d, harder task"]  # consecutive tasks, "<easy> → <hard>"
    lines = ["### The same rules on the paper's own numbers", "",
             "Each claim above judged by the same rule on the means of the paper's Tables I and II (its random-noise "
             "row standing in for Table I's random column; its Table I clean success the reference of (d)), beside "
             "this study's verdict above (on its complete entries; a task whose entries are incomplete on its first "
             "training seed alone, as its column says). After each verdict, the share of "
             f"{_REDRAWS} redraws of the episodes in which the same rule gives the same verdict: here a bootstrap "
             "over the test initial conditions (one weight per test seed, shared by every cell that ran it, so "
             "that an attacked cell moves with its clean reference), for the paper binomial draws at its means "
             f"(as {_PAPER_EPISODES['table_i']} episodes in Table I, {_PAPER_EPISODES['grey']} grey-box and "
             f"{_PAPER_EPISODES['black']} black-box in Table II, {_PAPER_EPISODES['random']} for its random row, "
             "whose count it does not state); episode noise alone, the training seeds not redrawn. Where the two "
             "verdicts differ and both keep theirs in at least "
             f"{_FIRM:.0%} of redraws, the difference between the settings changes a conclusion; where they agree, "
             "it changes digits only.", "",
             "| claim | " + " | ".join(f"{t}: paper | {t}: here"
                                       + (f" (seed {alone[t][0]} alone)" if t in alone else "") for t in tasks) + " |",
             "|---|" + "---|---|" * len(tasks)]
    lines += [f"| {name} | " + " | ".join(f"{cell('paper', (t, c))} | {cell('here', (t, c))}" for t in tasks) + " |"
              for c, name in _CLAIMS.items()]
    if pairs:  # in the column of the harder task of each pair
        into = {p.split(" → ")[1]: (p, "d, harder task") for p in pairs}
        lines.append("| (d) more on the harder task | " + " | ".join(
            f"{cell('paper', into[t])} | {cell('here', into[t])}" if t in into else "– | –" for t in tasks) + " |")
    keys = [(t, c) for t in tasks for c in _CLAIMS] + [(p, "d, harder task") for p in pairs]
    differ = [k for k in keys if _verdict(None) not in (paper[k], ours[k]) and _bare(paper[k]) != _bare(ours[k])]
    # firm: each side keeps its verdict in enough redraws (a side without episodes to redraw is taken as it is)
    firmly = [k for k in differ if all(firm[side].get(k, 1.0) >= _FIRM for side in firm)]
    if pairs:
        lines += ["", "(d) more on the harder task: the mean share of clean success the black-box UAPs take, easier "
                  "task → this one, over the pairs measured on both."]
    def name(k: tuple[str, str]) -> str:  # "(<task>) (<claim>)" without the outer brackets, marked where alone
        hard = k[0].split(" → ")[-1]  # of a pair of tasks, the harder one's column holds the verdict
        mark = f"{hard if hard != k[0] else ''} seed {alone[hard][0]} alone".strip() if hard in alone else ""
        return f"{k[0]}{f', {mark}' if mark else ''}) ({k[1]}"

    lines += ["", "Verdicts that differ ('not measured' on either side is not a difference): "
              + ("; ".join(f"({name(k)}): paper {cell('paper', k)}, here {cell('here', k)}" for k in differ)
                 if differ else "none") + "."]
    if differ:
        loose = [k for k in differ if k not in firmly]
        lines.append(f"Of these, firm on both sides (≥ {_FIRM:.0%} of redraws): "
                     + (", ".join(f"({name(k)})" for k in firmly) or "none")
                     + ("; within episode noise on at least one side: " + ", ".join(f"({name(k)})" for k in loose)
                        if loose else "") + ".")
    return lines + ["", "The paper's own numbers, claim by claim:", "", *paper_lines, ""]


def _uap_rows(root: Path, tasks: list[str], cells: dict) -> list[str]:
    """Per task, how each of Table I's UAPs was crafted — its attack loss over Algorithm 1's epochs, the kept
    snapshot and its validation success, the time — beside what it did (clean → UAP on the test seeds): a UAP
    whose loss barely rose is a weak attack, which its cell alone cannot tell from a robust policy."""
    from torchrl_uap.study.runner import uap_dir
    from torchrl_uap.transforms import UAPTransform

    lines = []
    for t in tasks:
        m = _manifest(root, t, "whitebox")
        if not m:
            continue
        e, n, h = float(m["experiment"]["eps255"]), int(m["experiment"]["episodes"]), int(m["profile"]["horizon"])
        rows = []
        for a in m["algorithms"]:
            for s in m["train_seeds"]:
                file = uap_dir(root, t, a, m["profile"]["encoder"], s, e) / "uap.safetensors"
                if not file.exists():
                    continue
                meta = UAPTransform.load(file).metadata
                losses = [float(r["loss"]) for r in meta.get("history") or []]
                rise = f"{(losses[-1] - losses[0]) / abs(losses[0]):+.0%}" if losses and losses[0] else "–"
                trend = f"{losses[0]:.4g} → {losses[-1]:.4g}" if losses else "–"
                kept = meta.get("epoch", "–")
                val = (meta.get("val_success") or {}).get(str(kept))
                minutes = (float(meta.get("craft_seconds", 0.0)) + float(meta.get("select_seconds", 0.0))) / 60
                clean, uap = (cells[t].get(k) for k in (("clean", None, a, s, 0.0, n, h), (a, s, a, s, e, n, h)))
                effect = " → ".join("–" if c is None else f"{c['success']:.2f}" for c in (clean, uap))
                data = str(meta.get("data_digest") or "–")[:8]
                rows.append(f"| {_display(a)} | {s} | {trend} | {rise} | {kept}"
                            f"{'' if val is None else f' ({float(val):.2f})'} | {minutes:.0f} min | {effect} | {data} |")
        if rows:
            lines += [f"### How Table I's UAPs were crafted — {t}", "",
                      "| BC policy | seed | attack loss, first → last epoch | its rise | kept epoch (validation success) "
                      "| crafting + selection | clean → UAP | attack data |", "|---|---|---|---|---|---|---|---|", *rows, "",
                      f"- {t}: ε = {e:g}/255; the loss is the algorithm's attack loss over Algorithm 1's epochs (each "
                      "UAP's `history`), its rise (last − first) / |first|; the kept epoch is the snapshot with the "
                      "lowest success on the validation seeds; clean → UAP: that policy seed's Table I cells; attack "
                      "data: the SHA-256 (first 8 digits) of the demonstrations it was crafted on (– where the UAP does "
                      "not record it)", ""]
    return lines


def _figure(png: Path, alt: str, entries: list[_Stat], draw) -> str:
    """The markdown line of a figure: ``draw()`` it into ``png`` if one of its ``entries`` has a value; else
    no figure (an old one removed) and a line that says so."""
    if any(entry.values for entry in entries):
        draw()
        return f"![{alt}]({png.name})"
    png.unlink(missing_ok=True)
    return "(no cell of this table has run yet: no figure)"


# ---------------------------------------------------------------------------- Fig. 2
def _sweep(root: Path, tasks: list[str], cells: dict, out: Path) -> tuple[list[str], dict]:
    lines, stats = [], {}
    for t in tasks:
        m = _manifest(root, t, "eps_sweep")
        if not m:
            continue
        x = m["experiment"]
        n, h = int(x["episodes"]), int(m["profile"]["horizon"])
        seeds = x.get("train_seeds") or m["train_seeds"]
        eps = [float(e) for e in x["eps255"]]
        keys, weak = [], _not_attacked(m, cells[t])
        narrow = _narrowed(m, weak)
        for a in m["algorithms"]:
            for e in eps:
                ks = _planned(cells[t], [("clean", None, a, s, 0.0, n, h) if e == 0 else (a, s, a, s, e, n, h)
                                         for s in seeds], weak, narrow)
                stats[(t, a, e)] = _stat(cells[t], ks)
                keys += ks
        lines += [f"## ε sweep — {t} (Fig. 2)", "", "| BC policy | " + " | ".join(f"{e:g}/255" for e in eps) + " |",
                  "|---|" + "---|" * len(eps)]
        for a in m["algorithms"]:
            lines.append(f"| {_display(a)} | " + " | ".join(str(stats[(t, a, e)]) for e in eps) + " |")
        png = out / f"eps_sweep_{t}.png"
        figure = _figure(png, "success vs eps", [stats[(t, a, e)] for a in m["algorithms"] for e in eps],
                         lambda: _plot_sweep(stats, t, m["algorithms"], eps, png, episodes=n))
        bars = ("one training seed: entries are that seed's success (no std); the plot's error bars are the "
                f"binomial standard error over its {n} episodes" if len(seeds) == 1
                else "mean(std) over training seeds, the plot's error bars that std (for an entry with one seed "
                f"in, the binomial standard error over its {n} episodes); [k/n]: k of n training seeds run so "
                "far, drawn as open markers")
        lines += ["", figure, "",
                  f"- {t}: UAP crafted per ε; " + ("" if seeds == m["train_seeds"] else f"sweep seeds {seeds}; ")
                  + f"{bars}; " + _setting(m, cells[t], keys, weak, narrow), ""]
    return lines, stats


def _error_bar(values: list[float], episodes: int) -> tuple[float, float]:
    """Mean and its error bar: the std over training seeds, or for a single seed the binomial
    standard error of its success rate over ``episodes``."""
    m, s = mean_std(values)
    return m, (s if len(values) > 1 else math.sqrt(m * (1 - m) / max(episodes, 1)))


def _plot_sweep(stats, task, algos, eps, path: Path, *, episodes: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    partial = False
    for a in algos:
        pts = [(e, *_error_bar(stats[(task, a, e)].values, episodes), stats[(task, a, e)].complete)
               for e in eps if stats[(task, a, e)].values]
        if pts:
            xs, ms, ss, done = zip(*pts)
            line = ax.errorbar(xs, ms, yerr=ss, marker="o", capsize=3, label=_display(a))
            # a point that still misses training seeds: open marker
            open_x = [(x, m) for x, m, d in zip(xs, ms, done) if not d]
            if open_x:
                partial = True
                ax.plot(*zip(*open_x), "o", markerfacecolor="white", color=line[0].get_color(), zorder=3)
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xticks(eps, [f"{e:g}" for e in eps])
    ax.set_xlabel("ε (× 1/255)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(f"{task}: success under the white-box UAP vs ε"
                 + ("\n(open marker: not all training seeds run yet)" if partial else ""), fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------- Table II
def _transfer(root: Path, tasks: list[str], cells: dict, out: Path | None,
              only: dict | None = None) -> tuple[list[str], dict]:
    """Table II's lines and entries (``out``: where its heatmap goes, ``None`` for none); ``only``: as
    :func:`_whitebox`'s."""
    lines, stats = [], {}
    for t in tasks:
        m = _manifest(root, t, "transfer")
        if not m:
            continue
        x = m["experiment"]
        e, n, h = float(x["eps255"]), int(x["episodes"]), int(m["profile"]["horizon"])
        seeds = (only or {}).get(t, m["train_seeds"])
        sources = [i for i in (x.get("source_seeds") or m["train_seeds"]) if i in seeds]
        attackers = x.get("attackers") or ["random", *m["algorithms"]]
        keys, weak = [], _not_attacked(m, cells[t])
        narrow = _narrowed(m, weak)
        for tgt in m["algorithms"]:  # the reference row: clean success on the same test seeds as the cells
            ref = {j: o for j in seeds if (o := _clean_on(cells[t], tgt, j, n, h)) is not None}
            expected = sum(j in ref or narrow.get(tgt, j) == j for j in seeds)  # a narrow target: its first seed
            stats[(t, "clean", tgt)] = _Stat([statistics.fmean(o.values()) for o in ref.values()], expected,
                                             list(ref.values()))
        for att in attackers:
            for tgt in m["algorithms"]:
                if att == "random":
                    ks = [("random", None, tgt, j, e, n, h) for j in seeds]
                else:
                    ks = [(att, i, tgt, j, e, n, h) for i in sources for j in seeds if not (att == tgt and i == j)]
                ks = _planned(cells[t], ks, weak, narrow)
                stats[(t, att, tgt)] = _stat(cells[t], ks)
                keys += ks
        lines += [f"## Table II — transfer, {t}", "", "| attacker \\ target | "
                  + " | ".join(_display(a) for a in m["algorithms"]) + " |", "|---|" + "---|" * len(m["algorithms"])]
        lines.append(f"| *clean, same {n} seeds* | "
                     + " | ".join(f"*{stats[(t, 'clean', tgt)]}*" for tgt in m["algorithms"]) + " |")
        for att in attackers:
            lines.append(f"| {_display(att)} | " + " | ".join(
                (f"**{stats[(t, att, tgt)]}**" if att == tgt else str(stats[(t, att, tgt)])) for tgt in m["algorithms"])
                + " |")
        png = None if out is None else out / f"transfer_{t}.png"
        figure = "" if png is None else _figure(png, "transfer heatmap", [stats[(t, a, tgt)] for a in
                                                                         ["clean", *attackers] for tgt in m["algorithms"]],
                                                lambda: _plot_heatmap(stats, t, ["clean", *attackers], m["algorithms"], png))
        lines += ["", figure, "",
                  f"- {t}: ε = {e:g}/255; bold diagonal = grey-box (UAP of seed i on seeds j ≠ i), off-diagonal = "
                  f"black-box (every source seed {sources} on every target seed); mean(std) over pairs; the clean row is "
                  f"each target seed's clean success on the same {n} test seeds (from its stored clean cell), "
                  "mean(std) over target seeds; "
                  + _setting(m, cells[t], keys, weak, narrow), ""]
    return lines, stats


def _plot_heatmap(stats, task, attackers, targets, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    grid = np.full((len(attackers), len(targets)), np.nan)
    for r, att in enumerate(attackers):
        for c, tgt in enumerate(targets):
            value = stats[(task, att, tgt)].mean
            if value is not None:
                grid[r, c] = value
    fig, ax = plt.subplots(figsize=(1.1 * len(targets) + 2, 0.55 * len(attackers) + 1.5))
    im = ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
    for r in range(len(attackers)):
        for c in range(len(targets)):
            ax.text(c, r, "–" if np.isnan(grid[r, c]) else f"{grid[r, c]:.2f}", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(targets)), [_display(a) for a in targets], fontsize=8)
    ax.set_yticks(range(len(attackers)), [("clean (same seeds)" if a == "clean" else _display(a)) for a in attackers],
                  fontsize=8)
    ax.set_xlabel("target policy")
    ax.set_ylabel("attacker")
    ax.set_title(f"{task}: success under transferred UAPs", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.04)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------- claims
def _numbers(parts) -> str:
    parts = list(parts)
    return f" — {', '.join(parts)}" if parts else ""


def _unmeasured(ok: bool | None, missing: list[str]) -> str:
    """What a verdict reached on part of the algorithms leaves out."""
    return f" ({', '.join(map(_display, missing))} not measured yet)" if ok is not None and missing else ""


def _verdict(ok: bool | None) -> str:
    return {True: "supported", False: "not supported", None: "not measured"}[ok]


def _noise(episodes: dict[str, int]) -> str:
    """How far a cell's success rate can move by chance: the binomial standard error's bound 0.5/√n for each
    table's episodes per cell (``{table: n}``); empty without any."""
    if not episodes:
        return ""
    bounds = ", ".join(f"{0.5 / math.sqrt(n):.2f} for {table}'s {n}-episode cells" for table, n in episodes.items())
    return (f" A success rate over n episodes has a binomial standard error of at most 0.5/√n: {bounds}, before the "
            "mean over seeds or pairs; a verdict decided by a smaller margin than that could turn with more episodes.")


def _claims(tasks: list[str], wb: dict, tr: dict, sw: dict | None = None,
            episodes: dict[str, int] | None = None, firm: dict[tuple[str, str], float] | None = None,
            more: Sequence[str] = ()) -> list[str]:
    """One line per claim of the paper and task, with the criterion and whether these numbers meet it;
    ``episodes``: ``{table: episodes per cell}``, for the paragraph on sampling noise; ``firm``: the share of
    episode redraws that keep each verdict (:func:`_stability`), said at the end of its line and, where it is
    low, in a closing line; ``more``: claim lines to list after these (:func:`_first_seed_claims`)."""
    lines = ["## The paper's claims against these numbers", "",
             "Judged on complete entries only (every seed or pair of the plan run): means over different "
             "subsets of seeds would not compare. Where a task's entries are incomplete, its claims are judged again "
             "on its first training seed alone (what a one-seed pass runs first), marked `(task, seed k alone)`."
             + _noise(episodes or {}) + (f" How often it does: `[kept in p of redraws]` after a verdict is the share "
                                         f"of {_REDRAWS} bootstrap redraws of the test episodes (one weight per test "
                                         "seed, shared by every cell that ran it) in which the same rule reaches the "
                                         "same verdict." if firm else ""), ""]
    claim = re.compile(r"- \((.+?)\) \(([a-e]|d, harder task)\) ")
    judged = []
    for line in _judge(tasks, wb, tr, sw)[0]:
        key = tuple(m.groups()) if (m := claim.match(line)) else None
        judged.append(line + (f" [kept in {firm[key]:.0%} of redraws]" if firm and key in firm else ""))
    judged += list(more)
    loose = [f"({t}) ({c}) {share:.0%}" for (t, c), share in (firm or {}).items() if share < _FIRM]
    if firm:
        judged += ["", f"Verdicts within episode noise (kept in fewer than {_FIRM:.0%} of redraws): "
                   + (", ".join(loose) if loose else "none") + "."]
    return lines + judged + [""]


def _judge(tasks: list[str], wb: dict, tr: dict, sw: dict | None = None, *,
           label: str = "") -> tuple[list[str], dict[tuple[str, str], str]]:
    """Claims (a)–(e) of each task (with its ε-sweep claim where ``sw`` has one) and (d, harder task) over the
    tasks: their lines, each tagged ``(<task><label>)``, and their short verdicts ``{(task, claim): verdict}``
    (for (d, harder task), ``task`` is ``"<easy> → <hard>"``)."""
    lines, black_box, verdicts = [], {}, {}
    harder = ("see (d, harder task) below" if len(tasks) > 1 else "needs another task's cells (not run here)")
    for t in tasks:
        task_lines, black_box[t], short = _task_claims(t, wb, tr, label=f"{t}{label}", harder=harder)
        lines += task_lines + _sweep_claim(t, sw or {})
        verdicts.update({(t, claim): v for claim, v in short.items()})
    hard_lines, short = _harder_task_claim(black_box, label=label)
    verdicts.update({(pair, "d, harder task"): v for pair, v in short.items()})
    return lines + hard_lines, verdicts


def _task_claims(t: str, wb: dict, tr: dict, *, label: str | None = None,
                 harder: str | None = None) -> tuple[list[str], dict, dict[str, str]]:
    """Claims (a)–(e) on task ``t``'s complete white-box and transfer entries, each line tagged ``(label)``
    (default: the task); (d) ends with ``'more on harder tasks': <harder>`` when given. Also returns the
    black-box pairs (d) judged, ``{(attacker, target): (success, the target's clean success)}``, and each claim's
    short verdict, ``{"a": "supported", ..., "d": "supported (16 of 20 pairs)", ...}``."""
    tag = f"- ({label or t})"
    lines = []
    # entries with some seeds run but not all: the verdicts below leave them out until they are complete
    wb_pending = sorted({_display(a) for (tt, a, _), s in wb.items() if tt == t and s.values and not s.complete})
    tr_started = [s for (tt, *_), s in tr.items() if tt == t and s.values]
    tr_pending = sum(not s.complete for s in tr_started)
    parts = ([f"Table I {', '.join(wb_pending)}"] if wb_pending else []) + (
        [f"Table II {tr_pending} of {len(tr_started)} started entries"] if tr_pending else [])
    if parts:
        lines.append(f"{tag} incomplete entries, left out of the verdicts below: {'; '.join(parts)}")
    g = {(a, k): s.mean for (tt, a, k), s in wb.items() if tt == t and s.complete}
    algos = sorted({a for a, _ in g})
    # a collapse needs something to collapse: algorithms below 0.2 clean success say nothing either way
    both = [a for a in algos if (a, "clean") in g and (a, "uap") in g and g[(a, "clean")] >= _MIN_CLEAN]
    collapse = [a for a in ("bc", "lstm_gmm", "dp", "vqbet") if a in both]
    a_ok = all(g[(a, "uap")] <= 0.5 * g[(a, "clean")] for a in collapse) if collapse else None
    low = [f"{_display(a)} {g[(a, 'clean')]:.2f}" for a in ("bc", "lstm_gmm", "dp", "vqbet")
           if g.get((a, "clean"), 1.0) < _MIN_CLEAN]
    lines.append(f"{tag} (a) white-box UAPs collapse BC, LSTM-GMM, DP, VQ-BeT (UAP ≤ half of clean): "
                 f"{_verdict(a_ok)}" + _numbers(f"{_display(a)} {g[(a, 'clean')]:.2f}→{g[(a, 'uap')]:.2f}"
                                                    for a in collapse)
                 + _unmeasured(a_ok, [a for a in ("bc", "lstm_gmm", "dp", "vqbet")
                                      if (a, "clean") not in g or ((a, "uap") not in g and g[(a, "clean")] >= _MIN_CLEAN)])
                 + (f"; below {_MIN_CLEAN:g} clean success, nothing to collapse: {', '.join(low)}" if low else ""))
    hurt = [a for a in both if (a, "random") in g and g[(a, "clean")] - g[(a, "uap")] >= 0.1]
    b_ok = (all(g[(a, "clean")] - g[(a, "random")] <= 0.5 * (g[(a, "clean")] - g[(a, "uap")]) for a in hurt)
            if hurt else None)
    lines.append(f"{tag} (b) random noise of the same ε hurts far less (its drop ≤ half the UAP's): "
                 f"{_verdict(b_ok)}" + _numbers(f"{_display(a)} random {g[(a, 'random')]:.2f}" for a in hurt))
    x = {(att, tgt): s.mean for (tt, att, tgt), s in tr.items() if tt == t and s.complete}
    targets = sorted({tgt for _, tgt in x})
    not_black = ("random", "clean")
    c_cols = [tgt for tgt in targets if (tgt, tgt) in x
              and any(att not in (*not_black, tgt) for att, tt in x if tt == tgt)]
    # per target column: its grey-box entry against the black-box attacker that hurt it most
    strongest = {tgt: min(((v, att) for (att, tt), v in x.items() if tt == tgt and att not in (*not_black, tgt)))
                 for tgt in c_cols}
    held = {tgt: x[(tgt, tgt)] <= strongest[tgt][0] for tgt in c_cols}
    c_ok = all(held.values()) if c_cols else None
    # a column that holds on its complete entries may already be contradicted by a black-box entry still running
    below = [f"{_display(att)}→{_display(tgt)} {s}" for (tt, att, tgt), s in sorted(tr.items())
             if tt == t and held.get(tgt) and att not in (*not_black, tgt) and s.values and not s.complete
             and s.mean < x[(tgt, tgt)]]
    lines.append(f"{tag} (c) grey-box is the strongest transfer (diagonal ≤ every black-box entry of its "
                 f"column): {_verdict(c_ok)}" + (f", holds in {sum(held.values())} of {len(held)} columns"
                                                 if held else "") + _numbers(
                     f"{_display(tgt)} grey-box {x[(tgt, tgt)]:.2f} {'≤' if held[tgt] else '>'} black-box "
                     f"{v:.2f} ({_display(att)})" for tgt, (v, att) in strongest.items())
                 + (f"; incomplete black-box entries already below their column's grey-box: {', '.join(below)}"
                    if below else ""))
    black = [(att, tgt) for att, tgt in x if att not in (*not_black, tgt)]
    # against clean success on the same test seeds where stored, else the white-box clean entry
    reference = {tgt: x.get(("clean", tgt), g.get((tgt, "clean"))) for tgt in targets}
    d_pairs = [(p, reference[p[1]]) for p in black if reference[p[1]] is not None]
    lost = sum(x[p] <= c - 0.1 for p, c in d_pairs)
    d_ok = (lost >= len(d_pairs) / 2) if d_pairs else None
    lines.append(f"{tag} (d) black-box UAPs transfer (at least half the attacker/target pairs lose ≥ 0.1 "
                 f"against the target's clean success on the same test seeds): {_verdict(d_ok)}"
                 + (f" — {lost} of {len(d_pairs)} pairs" if d_pairs else "")
                 + (f"; 'more on harder tasks': {harder}" if harder else ""))
    if "ibc" in both and len(both) > 1:
        rel = {a: (g[(a, "clean")] - g[(a, "uap")]) / max(g[(a, "clean")], 1e-9) for a in both}
        e_ok = min(rel, key=rel.get) == "ibc"
        lines.append(f"{tag} (e) IBC looks robust (smallest relative white-box drop of all algorithms): "
                     f"{_verdict(e_ok)}" + _numbers(f"{_display(a)} {v:.0%}" for a, v in rel.items()))
    else:
        e_ok = None
        lines.append(f"{tag} (e) IBC looks robust: {_verdict(None)}")
    short = {"a": _verdict(a_ok), "b": _verdict(b_ok),
             "c": _verdict(c_ok) + (f" ({sum(held.values())} of {len(held)} columns)" if held else ""),
             "d": _verdict(d_ok) + (f" ({lost} of {len(d_pairs)} pairs)" if d_pairs else ""), "e": _verdict(e_ok)}
    return lines, {p: (x[p], c) for p, c in d_pairs}, short


def _first_seed_entries(root: Path, tasks: list[str], cells: dict, wb: dict,
                        tr: dict) -> tuple[list[str], dict[str, tuple[int, dict, dict]]]:
    """The tasks whose entries are incomplete (more than one training seed planned, some entry not run on all of
    them: e.g. a second seed under way), and for every task with a white-box manifest its first training seed
    with its white-box and transfer entries on that seed alone, ``{task: (seed, wb, tr)}``."""
    manifests = {t: m for t in tasks if (m := _manifest(root, t, "whitebox"))}
    incomplete = [t for t, m in manifests.items() if len(m["train_seeds"]) > 1 and not all(
        s.complete or not s.values for (tt, *_), s in [*wb.items(), *tr.items()] if tt == t)]
    first = {}
    for t, m in manifests.items():
        only = {t: m["train_seeds"][:1]}
        first[t] = (only[t][0], _whitebox(root, [t], cells, only)[1], _transfer(root, [t], cells, None, only)[1])
    return incomplete, first


def _first_seed_claims(root: Path, tasks: list[str], cells: dict, wb: dict, tr: dict,
                       entries: tuple[list[str], dict] | None = None) -> list[str]:
    """The claims of each task whose entries are incomplete (:func:`_first_seed_entries`; ``entries``: its result,
    when already made), judged again on its first training seed alone; none for a task whose entries are all
    complete. Where there is such a task, (d, harder task) is judged again on every task's first seed alone too
    (when all tasks share that seed)."""
    incomplete, first = entries or _first_seed_entries(root, tasks, cells, wb, tr)
    if not incomplete:
        return []
    lines, black_box = [], {}
    for t, (seed, one_wb, one_tr) in first.items():
        task_lines, black_box[t], _ = _task_claims(t, one_wb, one_tr, label=f"{t}, seed {seed} alone")
        lines += task_lines if t in incomplete else []
    seeds = {seed for seed, _, _ in first.values()}
    if len(black_box) > 1 and len(seeds) == 1:
        lines += _harder_task_claim(black_box, label=f", seed {seeds.pop()} alone")[0]
    return lines


def _harder_task_claim(black_box: dict, label: str = "") -> tuple[list[str], dict[str, str]]:
    """Claim (d)'s second half, for each pair of consecutive tasks in the paper's order of difficulty (``TASKS``'
    order): over the black-box (attacker, target) pairs complete on both, whose target has ≥ 0.2 clean success on
    both, the mean share of that clean success the transferred UAP takes away is larger on the harder task.
    Returns its lines and short verdicts, ``{"<easy> → <hard>": verdict}``."""
    from torchrl_uap.envs.tasks import TASKS

    order = [t for t in TASKS if t in black_box]
    lines, short = [], {}
    for easy, hard in zip(order, order[1:]):
        common = sorted(p for p in set(black_box[easy]) & set(black_box[hard])
                        if min(black_box[easy][p][1], black_box[hard][p][1]) >= _MIN_CLEAN)
        head = (f"- ({easy} → {hard}{label}) (d, harder task) black-box UAPs transfer more on the harder task (mean "
                f"share of the target's clean success lost, over the black-box pairs measured on both): ")
        if not common:
            lines.append(head + _verdict(None))
            short[f"{easy} → {hard}"] = _verdict(None)
            continue
        share = {t: sum(1 - black_box[t][p][0] / black_box[t][p][1] for p in common) / len(common)
                 for t in (easy, hard)}
        pairs = ", ".join(f"{_display(att)}→{_display(tgt)}" for att, tgt in common)
        # a gain counts as a negative loss: say where, since a few-episode cell can gain by chance
        rose = {t: sum(black_box[t][p][0] > black_box[t][p][1] for p in common) for t in (easy, hard)}
        lines.append(head + f"{_verdict(share[hard] > share[easy])} — {easy} {share[easy]:.0%}, {hard} "
                            f"{share[hard]:.0%} over {len(common)} pair{'s' * (len(common) > 1)} ({pairs})"
                     + (f"; the target did better than clean in {rose[easy]} ({easy}) and {rose[hard]} ({hard}) of "
                        "them, counted as negative losses" if any(rose.values()) else ""))
        short[f"{easy} → {hard}"] = (f"{_verdict(share[hard] > share[easy])} ({share[easy]:.0%} → "
                                     f"{share[hard]:.0%} over {len(common)})")
    return lines, short


def _sweep_claim(task: str, sw: dict) -> list[str]:
    """Claim (e) read off Fig. 2: IBC keeps the largest share of its clean success over the swept ε > 0
    (mean over ε of min(1, UAP / clean)); with each algorithm's halving budget ε½ (the smallest ε whose
    success is ≤ half of clean). Judged only when every entry of the sweep is complete."""
    entries = {(a, e): st for (t, a, e), st in sw.items() if t == task and st.expected}  # planned ones
    if not entries:
        return []
    head = (f"- ({task}) (e, ε sweep) IBC is the most robust across budgets (largest mean share of clean success "
            "kept over ε > 0): ")
    missing = sum(not st.complete for st in entries.values())
    if missing:
        return [head + f"not judged yet, {missing} of {len(entries)} sweep entries incomplete"]
    algos = list(dict.fromkeys(a for a, _ in entries))  # the sweep's (the manifest's) order
    clean = {a: entries[(a, 0.0)].mean for a in algos if (a, 0.0) in entries}
    # as in (a): an algorithm below 0.2 clean success has nothing to lose
    eps = sorted({e for _, e in entries if e > 0})
    judged = [a for a in algos if clean.get(a, 0.0) >= _MIN_CLEAN and all((a, e) in entries for e in eps)] if eps else []
    kept, half = {}, {}
    for a in judged:
        ratios = [min(1.0, entries[(a, e)].mean / clean[a]) for e in eps]  # the sweep is a full grid
        kept[a] = sum(ratios) / len(ratios)
        half[a] = next((f"{e:g}" for e, r in zip(eps, ratios) if r <= 0.5), f">{eps[-1]:g}")
    ok = (max(kept, key=kept.get) == "ibc") if "ibc" in kept and len(kept) > 1 else None
    return [head + _verdict(ok) + _numbers(f"{_display(a)} {kept[a]:.0%} kept, ε½ {half[a]}" for a in judged)]


# ---------------------------------------------------------------------------- videos, perturbations
def _video(clean, attacked, path: Path, scale: int = 2, every: int = 2) -> Path:
    """Animated WebP, side by side: clean cameras | attacked cameras, one frame per ``every`` control
    steps played back at real time (20 Hz control); the shorter episode holds its last frame."""
    import imageio.v3 as iio
    import numpy as np

    cams = sorted(k for k in clean.keys(True, True) if isinstance(k, tuple) and k[0] == "pixels")
    length = max(clean.shape[0], attacked.shape[0])

    def row(ep, t):
        t = min(t, ep.shape[0] - 1)
        return np.concatenate([ep.get(k)[t].numpy() for k in cams], axis=1)

    gap = np.full((clean.get(cams[0]).shape[1], 4, 3), 255, np.uint8)
    frames = [np.concatenate([row(clean, t), gap, row(attacked, t)], axis=1).repeat(scale, 0).repeat(scale, 1)
              for t in range(0, length, every)]
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.stack(frames), extension=".webp", duration=50 * every, loop=0, quality=80)
    return path


def _media(root: Path, task: str, cells: dict, out: Path) -> list[str]:
    """One video and perturbation picture per policy seed (its largest white-box cell, i.e. Table I's), and
    per policy seed with UAPs at several ε one picture of them side by side (the ε sweep's)."""
    from torchrl_uap.attacks import save_uap_figure, save_uap_sweep_figure
    from torchrl_uap.collectors import load_frames
    from torchrl_uap.study.runner import uap_dir
    from torchrl_uap.transforms import UAPTransform

    def uap_file(c):
        return uap_dir(root, task, c["target"], c["encoder"], c["source_seed"], c["eps255"]) / "uap.safetensors"

    lines, made = [], set()
    clean = {(c["target"], c["target_seed"], c["horizon"]): c for c in cells.values() if c["attacker"] == "clean"}
    own = [c for c in cells.values() if c["attacker"] == c["target"] and c["source_seed"] == c["target_seed"]]
    for c in sorted(own, key=lambda c: (-c["episodes"], abs(c["eps255"] - 16))):  # Table I's cell first
        policy = (c["target"], c["target_seed"])
        ref = clean.get((*policy, c["horizon"]))
        if ref is None or policy in made:
            continue  # not yet run, or done
        a = load_frames(ref["path"]) if ref["path"] is not None else {}
        b = load_frames(c["path"]) if c["path"] is not None else {}
        common = sorted(set(a) & set(b))
        name = f"{task}_{c['target']}_seed{c['target_seed']}_eps{c['eps255']:g}"
        if not common:  # cells without episode images (archived ones): what an earlier render made, if it is here
            if (out / "videos" / f"{name}.webp").exists():
                made.add(policy)
                lines.append(f"- {_display(c['target'])} seed {c['target_seed']}: clean (left) vs white-box UAP "
                             f"ε = {c['eps255']:g}/255 (right), both cameras (rendered before, from its episodes)")
                lines.append(f"  ![clean vs attacked](videos/{name}.webp)")
                lines += [f"  ![{alt}](uaps/{png})" for alt, png in (("perturbation", f"{name}.png"), (
                    "UAPs across eps", f"{task}_{c['target']}_seed{c['target_seed']}_sweep.png"))
                          if (out / "uaps" / png).exists()]
            continue
        seed = common[0]
        made.add(policy)
        video = _video(a[seed], b[seed], out / "videos" / f"{name}.webp")
        lines.append(f"- {_display(c['target'])} seed {c['target_seed']}, test seed {seed}: clean (left) vs "
                     f"white-box UAP ε = {c['eps255']:g}/255 (right), both cameras")
        lines.append(f"  ![clean vs attacked](videos/{video.name})")
        if uap_file(c).exists():
            png = save_uap_figure(UAPTransform.load(uap_file(c)), a[seed][0], out / "uaps" / f"{name}.png",
                                  title=f"{task} {_display(c['target'])} seed {c['source_seed']}: "
                                        f"UAP ε={c['eps255']:g}/255")
            lines.append(f"  ![perturbation](uaps/{png.name})")
        files = sorted({uap_file(o) for o in own if (o["target"], o["target_seed"]) == policy and o["eps255"] > 0
                        and o["encoder"] == c["encoder"] and uap_file(o).exists()})
        if len(files) > 1:
            uaps = [UAPTransform.load(f) for f in files]
            png = save_uap_sweep_figure(uaps, a[seed][0], out / "uaps" / f"{task}_{c['target']}_seed"
                                        f"{c['target_seed']}_sweep.png",
                                        title=f"{task} {_display(c['target'])} seed {c['target_seed']}: "
                                              "its UAP at each ε")
            lines.append(f"  ![UAPs across eps](uaps/{png.name})")
    return [f"## Videos and perturbations — {task}", "", *lines, ""] if lines else []


def _checkpoints(root: Path, tasks: list[str], policies: Path, archive: Path | None = None) -> list[str]:
    """Per task, the study's checkpoints as trained: epochs, the kept (best-validation) epoch and its success,
    the seconds of the training epochs and the demonstrations they were trained on — from an archive's training
    records (``<root>/<task>/policies``) or, for a study root, from the ``train_policy`` runs under ``policies``
    (their demonstrations' digests from the ``archive`` exported beside it)."""
    from torchrl_uap.study.archive import recorded_digests
    from torchrl_uap.study.queue import training_in_progress

    lines = []
    for t in tasks:
        manifests = [m for m in (_manifest(root, t, n) for n in ("whitebox", "eps_sweep", "transfer")) if m]
        if not manifests:
            continue
        algos = list(dict.fromkeys(a for m in manifests for a in m["algorithms"]))
        encoders = {m["profile"]["encoder"] for m in manifests}
        where = root / t / "policies" if (root / t / "policies").is_dir() else policies
        records = root / t / "policies" if where != policies else (archive / t / "policies" if archive else None)
        rows, machines = [], []
        for algo in algos:
            for prefix in (f"{t}_{algo}_{e}_seed" for e in encoders):  # the study's run directories
                for run in sorted(where.glob(f"{prefix}*")) if where.is_dir() else []:
                    seed, summary = run.name[len(prefix):], run / "summary.json"
                    if not seed.isdigit() or not summary.exists() or training_in_progress(run):
                        continue  # not finished (an extended run's summary is its previous finish)
                    config = run / "config.json" if (run / "config.json").exists() else run / "best" / "config.json"
                    done = json.loads(summary.read_text())
                    kept = json.loads(config.read_text()).get("meta", {}) if config.exists() else {}
                    seconds = sum(float(h.get("seconds", 0.0)) for h in done["history"])
                    machines.append(done.get("machine"))
                    demos = recorded_digests(records / run.name).get(kept.get("data")) if records else None
                    rows.append((algos.index(algo), int(seed),
                                 f"| {_display(algo)} | {seed} | {done['epochs']} | {kept.get('epoch', '–')} "
                                 f"| {float(done['best_val_success']):.2f} | {seconds / 3600:.2f} h "
                                 f"| {_validation_time(done['history'])} | {demos[:8] if demos else '–'} |"))
        if rows:
            lines += [f"## Checkpoints — {t}", "", "| BC policy | seed | epochs | kept epoch | its validation success "
                      "| training epochs' time | validation time | demos |", "|---|---|---|---|---|---|---|---|",
                      *[r for *_, r in sorted(rows)], "",
                      "- finished training runs (`experiment=train`, the profile's recipe); the kept epoch is the one "
                      "with the best closed-loop success on the validation seeds (later epochs win ties); the "
                      "training time sums the epochs' seconds, the validation time the closed-loop validations' "
                      "(≥ where some validations were run before their time was recorded); demos: the SHA-256 "
                      "(first 8 digits) of the demonstrations it was trained on, as the archive records it "
                      "(`collect_demos` writes other bytes for the same seeds on another kind of CPU)",
                      f"- trained on: {_machines(machines, 'checkpoint')}", ""]
    return lines


def _validation_time(history: list[dict]) -> str:
    """The closed-loop validations' seconds of a training history, as hours; ``≥`` and the count where some
    validated epochs carry no time (runs trained before ``val_seconds`` was recorded), ``–`` where none do."""
    validated = [h for h in history if "val_success" in h]
    timed = [float(h["val_seconds"]) for h in validated if "val_seconds" in h]
    if not timed:
        return "–"
    hours = f"{sum(timed) / 3600:.2f} h"
    return hours if len(timed) == len(validated) else f"≥ {hours} ({len(timed)} of {len(validated)} timed)"


def write_report(root: str | Path, tasks: Sequence[str], out_dir: str | Path, *,
                 archive: str | Path | None = None, policies: str | Path = "runs/policies",
                 carry_mb: float = 16.0) -> Path:
    """Render the study's report for ``tasks`` from ``root`` (a study root or an archive of one) into
    ``out_dir``; returns its README. With ``archive``, the results it renders are first exported there
    (:func:`~torchrl_uap.study.archive.export_archive`, carrying unfinished training runs of at most
    ``carry_mb`` megabytes), so that a committed report carries its data."""
    from torchrl_uap.study.archive import export_archive
    from torchrl_uap.study.runner import uap_seconds

    root, out = Path(root), Path(out_dir)
    tasks = [str(t) for t in tasks]
    not_run = [t for t in tasks if not (root / t / "manifests").is_dir()]
    if len(not_run) == len(tasks):
        raise ConfigError(f"no study results under {root} for {tasks}: run "
                          "`python -m torchrl_uap.study.run experiment=whitebox task=<task>` first.")
    out.mkdir(parents=True, exist_ok=True)
    if archive is not None:
        for t in tasks:
            if t not in not_run:
                export_archive(root, t, archive, policies=policies, carry_mb=carry_mb)
    cells = {t: load_cells(root, t) for t in tasks}
    stale = {t: drop_stale(cells[t], root, t, policies) for t in tasks}
    wb_lines, wb = _whitebox(root, tasks, cells)
    sw_lines, sw = _sweep(root, tasks, cells, out)
    tr_lines, tr = _transfer(root, tasks, cells, out)
    media = [line for t in tasks for line in _media(root, t, cells[t], out)]
    seconds = sum(c["seconds"] for t in tasks for c in cells[t].values())
    uaps = [s for t in tasks for s in uap_seconds(root, t)]
    header = ["# UAP study report", "",
              f"Rendered from the stored cells under `{root}` (tasks {tasks}; {sum(map(len, cells.values()))} cells, "
              f"{seconds / 3600:.1f} h of evaluation episodes; {len(uaps)} UAPs, {sum(uaps) / 3600:.1f} h "
              "crafting and selecting them); rerun `python -m torchrl_uap.study.report` to refresh.", ""]
    if any(cells.values()):
        header += [f"Computed on: {_machines([c['machine'] for t in tasks for c in cells[t].values()], 'cell')}.", ""]
    if any(stale.values()):
        header += [f"Left out: {', '.join(f'{n} cells of {t}' for t, n in stale.items() if n)} computed on other "
                   "checkpoints or UAPs than those stored now (retrained or crafted again; the runner computes them "
                   "afresh).", ""]
    if not_run:
        one = len(not_run) == 1
        header += [f"Not run: {', '.join(not_run)} — nothing is stored for {'it' if one else 'them'} under `{root}` "
                   f"(no manifests), so {'its' if one else 'their'} claims below read 'not measured'; start with "
                   "`python -m torchrl_uap.study.run -m experiment=train,whitebox,transfer,eps_sweep "
                   f"task={not_run[0] if one else '<task>'}`.", ""]
    if archive is not None:
        where = Path(archive)
        where = where.relative_to(out) if where.is_relative_to(out) else where
        header[-1:] = ["", f"Its results (every cell's episodes, the manifests, the UAPs, the checkpoints and their training records) "
                       f"are archived in [`{where}`]({where}): render the tables and plots from them alone with "
                       f"`python -m torchrl_uap.study.report root={archive} out_dir=<dir>` (the videos need "
                       "the episode images, which are not archived).", ""]
    firm = _stability(tasks, wb, tr, _judge(tasks, wb, tr)[1])  # drawn once, for the claims and beside the paper's
    incomplete, first = _first_seed_entries(root, tasks, cells, wb, tr)
    text = "\n".join(header + wb_lines + _beside_paper(tasks, wb) + _uap_rows(root, tasks, cells) + sw_lines
                     + tr_lines + _transfer_beside_paper(tasks, tr)
                     + _claims(tasks, wb, tr, sw, _episodes(root, tasks), firm,
                               more=_first_seed_claims(root, tasks, cells, wb, tr, (incomplete, first)))
                     + _against_paper(tasks, wb, tr, firm, {t: first[t] for t in incomplete})
                     + _checkpoints(root, tasks, Path(policies), None if archive is None else Path(archive)) + media)
    readme = out / "README.md"
    readme.write_text(text)
    return readme


@hydra.main(config_path="../../configs", config_name="report", version_base="1.3")
@one_line_errors
def main(cfg: DictConfig) -> None:
    print(write_report(cfg.root, list(cfg.tasks), cfg.out_dir, archive=cfg.get("archive"),
                       policies=cfg.get("policies", "runs/policies"), carry_mb=float(cfg.get("carry_mb", 16.0))))


if __name__ == "__main__":
    main()
