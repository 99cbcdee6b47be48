"""The report's section on an earlier protocol: the same claims judged by the same rules on an earlier study's
cells (a study root or its archive, e.g. the first CPU protocol's ``docs/results/study/archive``), beside this
study's verdicts — per claim and task, whether the verdict changed, how firmly each side holds it, the numbers
behind both, and what changed between the protocols (their manifests' settings).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from torchrl_uap.study.report.claims import _CLAIMS
from torchrl_uap.study.report.load import _manifest, drop_stale, load_cells
from torchrl_uap.study.report.stats import _FIRM, _REDRAWS
from torchrl_uap.study.report.tables import _sweep, _transfer, _whitebox
from torchrl_uap.study.report.verdicts import _bare, _judge, _stability, _verdict

_EXPERIMENTS = ("whitebox", "transfer", "eps_sweep")


def earlier_entries(earlier: Path, tasks: list[str], policies: str | Path) -> tuple[dict, dict, dict, int]:
    """Table I, Table II and ε-sweep entries of the earlier study (its cells computed on the checkpoints and
    UAPs it holds now: an archive's own checkpoint records, else those under ``policies``) and how many of
    its cells were left out as stale."""
    cells = {t: load_cells(earlier, t) for t in tasks}
    stale = sum(drop_stale(cells[t], earlier, t, policies) for t in tasks)
    with tempfile.TemporaryDirectory() as scratch:  # its heatmaps and plots are not this report's
        wb = _whitebox(earlier, tasks, cells)[1]
        tr = _transfer(earlier, tasks, cells, Path(scratch))[1]
        sw = _sweep(earlier, tasks, cells, Path(scratch))[1]
    return wb, tr, sw, stale


def _flat(d: dict, prefix: str = "") -> dict[str, object]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def protocol_changes(root: Path, earlier: Path, tasks: list[str]) -> list[str]:
    """``"<experiment> (<task>): <setting> <earlier> → <now>"`` for every setting of the experiments'
    manifests (profile, experiment, policy overrides, seeds) that differs; the profile's name aside."""
    lines = []
    for t in tasks:
        for name in _EXPERIMENTS:
            now, then = _manifest(root, t, name), _manifest(earlier, t, name)
            if not now or not then:
                continue
            keep = (
                "experiment",
                "profile",
                "policy_overrides",
                "task_recipe",
                "train_seeds",
                "min_clean_success",
            )
            a = _flat({k: then.get(k) for k in keep})
            b = _flat({k: now.get(k) for k in keep})
            diff = [
                f"`{k}` {a.get(k, '—')} → {b.get(k, '—')}"
                for k in sorted(set(a) | set(b))
                if k != "profile.name" and a.get(k) != b.get(k)
            ]
            if diff:
                lines.append(f"- {name} ({t}): " + "; ".join(diff))
    return lines


def against_earlier(
    root: Path,
    earlier: Path,
    tasks: list[str],
    wb: dict,
    tr: dict,
    firm_here: dict | None,
    sw: dict | None = None,
    *,
    policies: str | Path = "runs/policies",
    reasons: dict | None = None,
) -> list[str]:
    """The section: every claim of every task (with the ε sweep's form of (e) where either study has one)
    judged on the earlier study's entries and on this one's (``sw``: its ε sweep's; ``firm_here``: its
    verdicts' firmness, when already drawn), changed or not, with the share of hierarchical redraws that
    keeps each verdict; a change where either side's entries of the task are incomplete is said to be on
    part of the plan, never firm; for each verdict that changed, both judgements' lines (the numbers behind
    them, and what is incomplete) and the reason it changed (``reasons``: ``{task: {claim: why}}``, the
    profile's ``verdict_changes``, claims ``a``–``e``, ``"e, ε sweep"`` and, under ``"lift → can"``, ``d``;
    said to be missing where a firm change has none); then the protocol's
    changes. ``policies``: where the checkpoints of an earlier study root (not an archive, which holds their
    records) are."""
    earlier = Path(earlier)
    tasks = [t for t in tasks if (earlier / t / "manifests").is_dir()]
    if not tasks:
        return []
    old_wb, old_tr, old_sw, stale = earlier_entries(earlier, tasks, policies)
    old_lines, old = _judge(tasks, old_wb, old_tr, old_sw, label=", earlier")
    new_lines, new = _judge(tasks, wb, tr, sw)
    firm = {
        "earlier": _stability(tasks, old_wb, old_tr, old, old_sw),
        "now": _stability(tasks, wb, tr, new, sw) if firm_here is None else firm_here,
    }
    # the tasks whose entries are incomplete on a side: "(<task><label>) incomplete entries, …"
    pending = {
        side: {
            t: line for t in tasks for line in lines if line.startswith(f"- ({t}{label}) incomplete entries")
        }
        for side, lines, label in (("earlier", old_lines, ", earlier"), ("now", new_lines, ""))
    }

    def cell(side: str, k) -> str:
        v, share = (old if side == "earlier" else new).get(k, _verdict(None)), firm[side].get(k)
        return v if share is None else f"{v} · {share}"

    sweeps = [(t, "e, ε sweep") for t in tasks if (t, "e, ε sweep") in old or (t, "e, ε sweep") in new]
    keys = [(t, c) for t in tasks for c in _CLAIMS] + sweeps + [k for k in new if k[1] == "d, harder task"]

    def unfinished(k) -> list[str]:  # its task(s) with incomplete entries on either side
        return [t for t in k[0].split(" → ") if any(t in pending[side] for side in pending)]

    def changed(k) -> str:
        a, b = old.get(k, _verdict(None)), new.get(k, _verdict(None))
        if _verdict(None) in (a, b):
            return "not measured on both" if a == b else "not measured on one side"
        if _bare(a) == _bare(b):
            return "no"
        if unfinished(k):
            return "yes, on part of the plan"
        both = all(k in firm[s] and firm[s][k].firm for s in firm)  # a share not drawn is not firm
        return "**yes**" if both else "yes, within the noise"

    def label(k) -> str:
        return {"e, ε sweep": "(e) IBC keeps the most on the ε sweep"}.get(
            k[1], _CLAIMS.get(k[1], "(d) more on the harder task")
        )

    lines = [
        "## Against the earlier protocol",
        "",
        f"Each claim judged by the same rules on the earlier study's complete entries (`{earlier}`"
        + (f", {stale} of its cells left out as computed on other inputs than it holds" if stale else "")
        + ") and on this study's, with the share of "
        f"{_REDRAWS} hierarchical redraws (training seeds, then episodes) that keeps each verdict. A change "
        f"is firm (**yes**) where both sides keep their verdicts in at least {_FIRM:.0%} of redraws (and "
        "enough redraws can judge them); one where a side's entries of the task are still incomplete is "
        "on part of the plan: its verdict may move as the rest comes in.",
        "",
        "| task | claim | earlier | now | changed |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {k[0]} | {label(k)} | {cell('earlier', k)} | {cell('now', k)} | {changed(k)} |" for k in keys
    ]
    moved = [k for k in keys if changed(k).startswith(("**yes", "yes"))]
    if moved:
        lines += ["", "Why, in numbers: each changed verdict's judgement, earlier then now.", ""]
        for k in moved:
            tag = f"({k[0]}, earlier) ({k[1]})", f"({k[0]}) ({k[1]})"
            lines += [pending["earlier"][t] for t in unfinished(k) if t in pending["earlier"]]
            lines += [line for line in old_lines if line.startswith(f"- {tag[0]}")]
            lines += [pending["now"][t] for t in unfinished(k) if t in pending["now"]]
            lines += [line for line in new_lines if line.startswith(f"- {tag[1]}")]
            mine = (reasons or {}).get(k[0]) or {}  # keyed by the task (a pair "lift → can" for (d)'s form)
            why = mine.get(k[1]) or (mine.get("d") if k[1] == "d, harder task" else None)
            if why:
                noise = (
                    "" if changed(k) == "**yes**" else " (a change within the noise or on part of the plan)"
                )
                lines.append(f"- ({k[0]}) ({k[1]}) why it changed{noise}: {why}")
            elif changed(k) == "**yes**":
                lines.append(
                    f"- ({k[0]}) ({k[1]}) why it changed: no reason is recorded yet (`verdict_changes` in "
                    "the profile)"
                )
    changes = protocol_changes(root, earlier, tasks)
    lines += ["", "What changed between the protocols (the experiments' manifests, earlier → now):", ""]
    lines += changes or ["- nothing in the manifests: the same settings"]
    return lines + [""]
