"""The report's tables: Table I (white-box), the ε sweep (Fig. 2's numbers, with its plot) and Table II
(transfer, with its heatmap) as markdown lines and their entries; the same tables beside the paper's; how
Table I's UAPs were crafted; the checkpoints as trained; and each table's settings line.
:func:`_first_seed_entries` makes the white-box and transfer entries of a task's first training seed alone,
for the claims judged on it.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from torchrl_uap.study.report.figures import _figure, _plot_heatmap, _plot_sweep
from torchrl_uap.study.report.load import (
    _clean_on,
    _display,
    _machines,
    _manifest,
    _narrowed,
    _not_attacked,
    _planned,
)
from torchrl_uap.study.report.stats import _Stat, _stat


def _setting(
    m: dict, cells: dict, keys: list[tuple], weak: dict | None = None, narrow: dict | None = None
) -> str:
    p = m["profile"]
    present = sum(k in cells for k in keys)
    failed = sum(cells[k]["failed"] for k in keys if k in cells)
    options = "; ".join(
        f"{_display(a)} " + ", ".join(f"{k}={v}" for k, v in o.items())
        for a, o in (m.get("policy_overrides") or {}).items()
    )
    recipes = "; ".join(f"{_display(a)} {' '.join(o)}" for a, o in (m.get("task_recipe") or {}).items())
    return (
        f"{m['experiment']['episodes']} test episodes per cell, horizon {p['horizon']}, {p['image_size']} "
        f"px, {p['encoder']} encoder, training seeds {m['train_seeds']}"
        + (f", inference options: {options}" if options else "")
        + (f", this task's additions to the training recipes: {recipes}" if recipes else "")
        + f"; {present}/{len(keys)} cells run"
        + (f", {failed} episode(s) failed with an exception (counted as failures)" if failed else "")
        + (
            f"; not attacked, nor used to attack (clean success below min_clean_success="
            f"{m['min_clean_success']:g}; their cells not counted): "
            + ", ".join(f"{_display(a)} seed {s} ({v:.2f})" for (a, s), v in weak.items())
            if weak
            else ""
        )
        + (
            "; kept at their first seed, the others neither trained nor run (widen_below_floor=false): "
            + ", ".join(f"{_display(a)} (seed {s})" for a, s in narrow.items())
            if narrow
            else ""
        )
    )


# ---------------------------------------------------------------------------- Table I
def _whitebox(root: Path, tasks: list[str], cells: dict, only: dict | None = None) -> tuple[list[str], dict]:
    """Table I's lines and entries; ``only``: ``{task: seeds}`` to take instead of the manifest's training
    seeds."""
    lines, stats = [], {}
    manifests = {t: _manifest(root, t, "whitebox") for t in tasks}
    manifests = {t: m for t, m in manifests.items() if m}
    if not manifests:
        return lines, stats
    algos = list(dict.fromkeys(a for m in manifests.values() for a in m["algorithms"]))
    lines += [
        "## Table I — white-box UAPs",
        "",
        "| BC policy | " + " | ".join(f"{t}: clean | {t}: random | {t}: UAP" for t in manifests) + " |",
        "|---|" + "---|---|---|" * len(manifests),
    ]
    settings = []
    for t, m in manifests.items():
        e, n, h = (
            float(m["experiment"]["eps255"]),
            int(m["experiment"]["episodes"]),
            int(m["profile"]["horizon"]),
        )
        keys, weak = [], _not_attacked(m, cells[t])
        narrow = _narrowed(m, weak)
        seeds = (only or {}).get(t, m["train_seeds"])
        for a in m["algorithms"]:
            groups = {
                "clean": [("clean", None, a, s, 0.0, n, h) for s in seeds],
                "random": [("random", None, a, s, e, n, h) for s in seeds],
                "uap": [(a, s, a, s, e, n, h) for s in seeds],
            }
            for g, ks in groups.items():
                ks = _planned(cells[t], ks, weak, narrow)
                stats[(t, a, g)] = _stat(cells[t], ks)
                keys += ks
        settings.append(f"- {t}: ε = {e:g}/255; " + _setting(m, cells[t], keys, weak, narrow))
    for a in algos:
        row = [str(stats.get((t, a, g), "–")) for t in manifests for g in ("clean", "random", "uap")]
        lines.append(f"| {_display(a)} | " + " | ".join(row) + " |")
    lines += [
        "",
        "Mean(std) of the success rate over training seeds; [k/n]: only k of the n seeds run so far.",
        "",
        *settings,
        "",
    ]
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
        return f"{clean} → " + (
            "not attacked (clean below the floor)" if uap is None or not uap.expected else str(uap)
        )

    lines = [
        "### Table I beside the paper's",
        "",
        "| BC policy | " + " | ".join(f"{t}: paper | {t}: here" for t in tasks) + " |",
        "|---|" + "---|---|" * len(tasks),
    ]
    lines += [
        f"| {_display(a)} | " + " | ".join(f"{paper(t, a)} | {ours(t, a)}" for t in tasks) + " |"
        for a in algos
    ]
    return lines + [
        "",
        "- clean → white-box UAP (ε = 16/255), mean(std) over training seeds. The paper: its Table I, "
        "3 seeds × 50 episodes on robomimic's proficient-human demonstrations with its encoders and "
        "horizons; here: this study's scripted demonstrations and CPU profile (settings above). The two "
        "share the protocol, not the setting: compare what collapses, not the digits.",
        "",
    ]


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
        lines += [
            f"### Table II beside the paper's — {t}",
            "",
            "| attacker \\ target (paper · here) | " + " | ".join(_display(a) for a in targets) + " |",
            "|---|" + "---|" * len(targets),
        ]
        for att in attackers:
            row = [
                f"{PAPER_TABLE_II[t][att][PAPER_TABLE_II_TARGETS.index(tgt)][0]:.2f} · "
                f"{ours.get((att, tgt), '–')}"
                for tgt in targets
            ]
            lines.append(f"| {_display(att)} | " + " | ".join(row) + " |")
        lines += [
            "",
            f"- {t}: the paper's mean (its Table II: grey-box diagonal over 6 seed pairs, black-box over 9, "
            "10 rollouts each) · this study's entry of Table II above; the same caveat as for Table I",
            "",
        ]
    return lines


def _uap_rows(root: Path, tasks: list[str], cells: dict) -> list[str]:
    """Per task, how each of Table I's UAPs was crafted — its attack loss over Algorithm 1's epochs, the kept
    snapshot and its validation success, the time — beside what it did (clean → UAP on the test seeds): a UAP
    whose loss barely rose is a weak attack, which its cell alone cannot tell from a robust policy."""
    from torchrl_uap.attacks.crafting import crafting_seconds, loss_rise
    from torchrl_uap.study.cells import uap_dir
    from torchrl_uap.transforms import UAPTransform

    lines = []
    for t in tasks:
        m = _manifest(root, t, "whitebox")
        if not m:
            continue
        e, n, h = (
            float(m["experiment"]["eps255"]),
            int(m["experiment"]["episodes"]),
            int(m["profile"]["horizon"]),
        )
        rows = []
        for a in m["algorithms"]:
            for s in m["train_seeds"]:
                file = uap_dir(root, t, a, m["profile"]["encoder"], s, e) / "uap.safetensors"
                if not file.exists():
                    continue
                meta = UAPTransform.load(file).metadata
                losses = [float(r["loss"]) for r in meta.get("history") or []]
                rise = loss_rise(meta.get("history") or [])
                rise = "–" if rise is None else f"{rise:+.0%}"
                trend = f"{losses[0]:.4g} → {losses[-1]:.4g}" if losses else "–"
                kept = meta.get("epoch", "–")
                val = (meta.get("val_success") or {}).get(str(kept))
                minutes = crafting_seconds(meta) / 60
                clean, uap = (
                    cells[t].get(k) for k in (("clean", None, a, s, 0.0, n, h), (a, s, a, s, e, n, h))
                )
                effect = " → ".join("–" if c is None else f"{c['success']:.2f}" for c in (clean, uap))
                data = str(meta.get("data_digest") or "–")[:8]
                rows.append(
                    f"| {_display(a)} | {s} | {trend} | {rise} | {kept}"
                    f"{'' if val is None else f' ({float(val):.2f})'} | {_strength(meta)} "
                    f"| {minutes:.0f} min | {effect} | {data} |"
                )
        if rows:
            lines += [
                f"### How Table I's UAPs were crafted — {t}",
                "",
                "| BC policy | seed | attack loss, first → last epoch | its rise | kept epoch (validation "
                "success) | strength check | crafting + selection | clean → UAP | attack data |",
                "|---|---|---|---|---|---|---|---|---|",
                *rows,
                "",
                f"- {t}: ε = {e:g}/255; the loss is the algorithm's attack loss over Algorithm 1's epochs "
                "(each UAP's `history`), its rise (last − first) / |first|; the kept epoch is the snapshot "
                "with the lowest success on the validation seeds; clean → UAP: that policy seed's Table I "
                "cells; strength check: where the loss rose less than the check's threshold, both tries "
                "(epochs, loss rise, success on validation seeds neither was selected on) and which was "
                "kept, the loss and epoch columns being the kept one's (– where no check ran); crafting + "
                "selection: both tries' where there were two, their head-to-head included; attack data: "
                "the SHA-256 (first 8 digits) of the demonstrations it was crafted on (– where the UAP does "
                "not record it)",
                "",
            ]
    return lines


def _strength(meta: dict) -> str:
    """The strength check of a UAP's file, for its table row: each try and the kept one."""
    check = meta.get("strengthened")
    if not check:
        return "–"
    tries = check.get("tries") or {}
    sign = -1.0 if check.get("targeted") else 1.0  # a targeted UAP's strength: how far its loss fell
    if set(tries) == {"first"}:
        rise = tries["first"].get("loss_rise")
        moved = "fell" if check.get("targeted") else "rose"
        return (
            f"{moved} {abs(rise):.0%} ≥ {float(check['min_rise']):.0%}: once" if rise is not None else "once"
        )

    def one(name: str, t: dict) -> str:
        rise = "–" if t.get("loss_rise") is None else f"{sign * t['loss_rise']:+.0%}"
        score = t.get("head_to_head", t.get("val_success"))
        return f"{name} {t.get('epochs')} ep, {rise}, {score:.2f}"

    return " · ".join(one(n, t) for n, t in tries.items()) + f" → {check.get('kept')}"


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
                ks = _planned(
                    cells[t],
                    [("clean", None, a, s, 0.0, n, h) if e == 0 else (a, s, a, s, e, n, h) for s in seeds],
                    weak,
                    narrow,
                )
                stats[(t, a, e)] = _stat(cells[t], ks)
                keys += ks
        lines += [
            f"## ε sweep — {t} (Fig. 2)",
            "",
            "| BC policy | " + " | ".join(f"{e:g}/255" for e in eps) + " |",
            "|---|" + "---|" * len(eps),
        ]
        for a in m["algorithms"]:
            lines.append(f"| {_display(a)} | " + " | ".join(str(stats[(t, a, e)]) for e in eps) + " |")
        png = out / f"eps_sweep_{t}.png"
        figure = _figure(
            png,
            "success vs eps",
            [stats[(t, a, e)] for a in m["algorithms"] for e in eps],
            lambda: _plot_sweep(stats, t, m["algorithms"], eps, png, episodes=n),
        )
        bars = (
            "one training seed: entries are that seed's success (no std); the plot's error bars are the "
            f"binomial standard error over its {n} episodes"
            if len(seeds) == 1
            else "mean(std) over training seeds, the plot's error bars that std (for an entry with one seed "
            f"in, the binomial standard error over its {n} episodes); [k/n]: k of n training seeds run so "
            "far, drawn as open markers"
        )
        lines += [
            "",
            figure,
            "",
            f"- {t}: UAP crafted per ε; "
            + ("" if seeds == m["train_seeds"] else f"sweep seeds {seeds}; ")
            + f"{bars}; "
            + _setting(m, cells[t], keys, weak, narrow),
            "",
        ]
    return lines, stats


# ---------------------------------------------------------------------------- Table II
def _transfer(
    root: Path, tasks: list[str], cells: dict, out: Path | None, only: dict | None = None
) -> tuple[list[str], dict]:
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
            expected = sum(
                j in ref or narrow.get(tgt, j) == j for j in seeds
            )  # a narrow target: its first seed
            stats[(t, "clean", tgt)] = _Stat(
                [statistics.fmean(o.values()) for o in ref.values()],
                expected,
                list(ref.values()),
                [((tgt, int(j)),) for j in ref],
            )
        for att in attackers:
            for tgt in m["algorithms"]:
                if att == "random":
                    ks = [("random", None, tgt, j, e, n, h) for j in seeds]
                else:
                    ks = [
                        (att, i, tgt, j, e, n, h)
                        for i in sources
                        for j in seeds
                        if not (att == tgt and i == j)
                    ]
                ks = _planned(cells[t], ks, weak, narrow)
                stats[(t, att, tgt)] = _stat(cells[t], ks)
                keys += ks
        lines += [
            f"## Table II — transfer, {t}",
            "",
            "| attacker \\ target | " + " | ".join(_display(a) for a in m["algorithms"]) + " |",
            "|---|" + "---|" * len(m["algorithms"]),
        ]
        lines.append(
            f"| *clean, same {n} seeds* | "
            + " | ".join(f"*{stats[(t, 'clean', tgt)]}*" for tgt in m["algorithms"])
            + " |"
        )
        for att in attackers:
            lines.append(
                f"| {_display(att)} | "
                + " | ".join(
                    (f"**{stats[(t, att, tgt)]}**" if att == tgt else str(stats[(t, att, tgt)]))
                    for tgt in m["algorithms"]
                )
                + " |"
            )
        png = None if out is None else out / f"transfer_{t}.png"
        figure = (
            ""
            if png is None
            else _figure(
                png,
                "transfer heatmap",
                [stats[(t, a, tgt)] for a in ["clean", *attackers] for tgt in m["algorithms"]],
                lambda: _plot_heatmap(stats, t, ["clean", *attackers], m["algorithms"], png),
            )
        )
        lines += [
            "",
            figure,
            "",
            f"- {t}: ε = {e:g}/255; bold diagonal = grey-box (UAP of seed i on seeds j ≠ i), off-diagonal = "
            f"black-box (every source seed {sources} on every target seed); mean(std) over pairs; the clean "
            f"row is each target seed's clean success on the same {n} test seeds (from its stored clean "
            "cell), mean(std) over target seeds; " + _setting(m, cells[t], keys, weak, narrow),
            "",
        ]
    return lines, stats


# ---------------------------------------------------------------------------- one seed alone
def _first_seed_entries(
    root: Path, tasks: list[str], cells: dict, wb: dict, tr: dict
) -> tuple[list[str], dict[str, tuple[int, dict, dict]]]:
    """The tasks whose entries are incomplete (more than one training seed planned, some entry not run on all
    of
    them: e.g. a second seed under way), and for every task with a white-box manifest its first training seed
    with its white-box and transfer entries on that seed alone, ``{task: (seed, wb, tr)}``."""
    manifests = {t: m for t in tasks if (m := _manifest(root, t, "whitebox"))}
    incomplete = [
        t
        for t, m in manifests.items()
        if len(m["train_seeds"]) > 1
        and not all(s.complete or not s.values for (tt, *_), s in [*wb.items(), *tr.items()] if tt == t)
    ]
    first = {}
    for t, m in manifests.items():
        only = {t: m["train_seeds"][:1]}
        first[t] = (
            only[t][0],
            _whitebox(root, [t], cells, only)[1],
            _transfer(root, [t], cells, None, only)[1],
        )
    return incomplete, first


# ---------------------------------------------------------------------------- checkpoints
def _trained_runs(root: Path, task: str, policies: Path) -> list[tuple[str, int, Path, dict]]:
    """The finished training runs of ``task``'s study checkpoints, ``(algorithm, seed, run dir, summary)`` in
    the manifests' algorithm order, then by seed: from an archive's training records
    (``<root>/<task>/policies``) or, for a study root, the ``train_policy`` runs under ``policies``."""
    from torchrl_uap.study.queue import training_in_progress

    manifests = [m for m in (_manifest(root, task, n) for n in ("whitebox", "eps_sweep", "transfer")) if m]
    algos = list(dict.fromkeys(a for m in manifests for a in m["algorithms"]))
    encoders = {m["profile"]["encoder"] for m in manifests}
    where = root / task / "policies" if (root / task / "policies").is_dir() else policies
    runs = []
    for algo in algos:
        for prefix in (f"{task}_{algo}_{e}_seed" for e in encoders):  # the study's run directories
            for run in sorted(where.glob(f"{prefix}*")) if where.is_dir() else []:
                seed, summary = run.name[len(prefix) :], run / "summary.json"
                if not seed.isdigit() or not summary.exists() or training_in_progress(run):
                    continue  # not finished (an extended run's summary is its previous finish)
                runs.append((algo, int(seed), run, json.loads(summary.read_text())))
    return sorted(runs, key=lambda r: (algos.index(r[0]), r[1]))


def _checkpoints(root: Path, tasks: list[str], policies: Path, archive: Path | None = None) -> list[str]:
    """Per task, the study's checkpoints as trained: epochs, the kept (best-validation) epoch and its success,
    the seconds of the training epochs and the demonstrations they were trained on — from an archive's
    training records (``<root>/<task>/policies``) or, for a study root, from the ``train_policy`` runs under
    ``policies`` (their demonstrations' digests from the ``archive`` exported beside it)."""
    from torchrl_uap.study.archive import recorded_digests

    lines = []
    for t in tasks:
        archived = (root / t / "policies").is_dir()
        records = root / t / "policies" if archived else (archive / t / "policies" if archive else None)
        rows, machines = [], []
        for algo, seed, run, done in _trained_runs(root, t, policies):
            config = run / "config.json" if (run / "config.json").exists() else run / "best" / "config.json"
            kept = json.loads(config.read_text()).get("meta", {}) if config.exists() else {}
            seconds = sum(float(h.get("seconds", 0.0)) for h in done["history"])
            machines.append(done.get("machine"))
            demos = recorded_digests(records / run.name).get(kept.get("data")) if records else None
            weights = next(
                (
                    w
                    for f, w in (
                        ("model.safetensors", "in the archive"),
                        ("weights_omitted.json", "digest only"),
                    )
                    if records is not None and (records / run.name / f).exists()
                ),
                "–",
            )
            rows.append(
                f"| {_display(algo)} | {seed} | {done['epochs']} | {kept.get('epoch', '–')} "
                f"| {float(done['best_val_success']):.2f} | {seconds / 3600:.2f} h "
                f"| {_validation_time(done['history'])} | {demos[:8] if demos else '–'} |" + f" {weights} |"
            )
        if rows:
            lines += [
                f"## Checkpoints — {t}",
                "",
                "| BC policy | seed | epochs | kept epoch | its validation success "
                "| training epochs' time | validation time | demos | weights |",
                "|---|---|---|---|---|---|---|---|---|",
                *rows,
                "",
                "- finished training runs (`experiment=train`, the profile's recipe); the kept epoch is the "
                "one with the best closed-loop success on the validation seeds (later epochs win ties); the "
                "training time sums the epochs' seconds, the validation time the closed-loop validations' "
                "(≥ where some validations were run before their time was recorded); demos: the SHA-256 "
                "(first 8 digits) of the demonstrations it was trained on, as the archive records it "
                "(`collect_demos` writes other bytes for the same seeds on another kind of CPU); weights: in "
                "the archive, or there by their digest only (larger than the export's `weights_mb`: a "
                "machine without them trains the run again)",
                f"- trained on: {_machines(machines, 'checkpoint')}",
                "",
            ]
    return lines


def _curve(history: list[dict]) -> str:
    """A training run's validation curve, ``success@step`` (``@epoch N`` where the step is not recorded).

    >>> _curve([{"epoch": 1, "step": 2500, "val_success": 0.45}, {"epoch": 2, "step": 3000},
    ...         {"epoch": 3, "step": 5000, "val_success": 0.8}])
    '0.45@2.5k, 0.80@5k'
    """

    def at(h: dict) -> str:
        return f"{h['step'] / 1000:g}k" if "step" in h else f"epoch {h['epoch']}"

    return ", ".join(f"{float(h['val_success']):.2f}@{at(h)}" for h in history if "val_success" in h)


def _targets(
    root: Path,
    tasks: list[str],
    wb: dict,
    policies: Path,
    targets: dict | None,
    missed: dict | None = None,
) -> list[str]:
    """Table I's clean success set against the protocol's targets (``targets``: ``{task: {algorithm: least
    mean clean success over training seeds}}``, an algorithm without one reported as it is): met, missed (with
    the reason given in ``missed``, ``{task: {algorithm: why}}``, and each seed's validation curve) or not yet
    judged (seeds missing)."""
    if not targets:
        return []
    missed = missed or {}
    rows, notes = [], []
    for t in tasks:
        algos = list(dict.fromkeys(a for tt, a, g in wb if tt == t and g == "clean"))
        planned = set((_manifest(root, t, "whitebox") or {}).get("train_seeds", []))
        runs = {(a, s): done for a, s, _, done in _trained_runs(root, t, policies) if s in planned}
        for a in algos:
            clean, goal = wb[(t, a, "clean")], (targets.get(t) or {}).get(a)
            seeds = sorted(s for aa, s in runs if aa == a)
            validation = ", ".join(f"{float(runs[(a, s)]['best_val_success']):.2f}" for s in seeds) or "–"
            if goal is None:
                verdict = "no target: reported"
            elif not clean.values:
                verdict = "not yet measured"
            elif not clean.complete:
                below = "above" if clean.mean >= float(goal) else "below"
                verdict = f"not yet judged ({len(clean.values)} of {clean.expected} seeds; {below} so far)"
            elif clean.mean >= float(goal):
                verdict = "met"
            else:
                why = (missed.get(t) or {}).get(a)
                verdict = "**missed**"
                curves = "; ".join(f"seed {s}: {_curve(runs[(a, s)]['history']) or '–'}" for s in seeds)
                curves = curves or "no finished training run found"
                notes.append(
                    f"- {t}, {_display(a)}: {clean.mean:.2f} against ≥ {float(goal):.2f}. "
                    + (f"{why} " if why else "No reason is recorded yet (`missed_targets` in the profile). ")
                    + f"Validation curves (success on the validation seeds at each gradient step): {curves}."
                )
            rows.append(
                f"| {t} | {_display(a)} | {'≥ %.2f' % float(goal) if goal is not None else '–'} | {clean} "
                f"| {validation} | {verdict} |"
            )
    if not rows:
        return []
    return [
        "### Clean success against the protocol's targets",
        "",
        "| task | BC policy | target | clean (test seeds) | best validation, per seed | |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        "- target: the least mean clean success over training seeds the protocol sets out to reach (the "
        "profile's `clean_targets`); clean: Table I's, mean(std) over training seeds on the test seeds; "
        "best validation: each finished checkpoint's best closed-loop success on the validation seeds, by "
        "which it was kept",
        *notes,
        "",
    ]


def _validation_time(history: list[dict]) -> str:
    """The closed-loop validations' seconds of a training history, as hours; ``≥`` and the count where some
    validated epochs carry no time (runs trained before ``val_seconds`` was recorded), ``–`` where none do."""
    validated = [h for h in history if "val_success" in h]
    timed = [float(h["val_seconds"]) for h in validated if "val_seconds" in h]
    if not timed:
        return "–"
    hours = f"{sum(timed) / 3600:.2f} h"
    return hours if len(timed) == len(validated) else f"≥ {hours} ({len(timed)} of {len(validated)} timed)"
