"""Collect the recipe search's validation curves into docs/results/recipes/ and plot them.

    python docs/results/recipe_curves.py [--runs DIR ...] [--out docs/results/recipes]

The runs are those of the search plans (runs/recipes/*) and the second protocol's own training runs — its
training seed 0 is trained with the chosen recipe, validated the same way — on disk (runs/policies/cpu_v2/*)
or in its archive (docs/results/study_cpu_v2/archive/<task>/{policies,training}/*), wherever they are now.
For every run it writes ``<out>/<name>.json`` — the run's settings and its per-epoch records (gradient step,
training loss, validation success on validation seeds, image reliance, seconds) as far as it has got, from
its ``summary.json`` once finished, else from the training state that ``train_policy`` rewrites after each
epoch — and then ``<out>/curves.png`` (validation success against gradient steps, one panel per task) and
``<out>/curves.md`` (one table per run, validations only). Curves of runs whose directory is gone (another
machine) are kept from their JSON; a run further along replaces its namesake's JSON, never one behind it.
"""

from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path

RUNS = [
    "runs/recipes",
    "runs/policies/cpu_v2",
    "docs/results/study_cpu_v2/archive/*/policies",
    "docs/results/study_cpu_v2/archive/*/training",
]


def read_run(run: Path) -> dict | None:
    config, state, summary = run / "train_config.json", run / "last" / "state.json", run / "summary.json"
    if not config.exists() or not (state.exists() or summary.exists()):
        return None
    cfg = json.loads(config.read_text())
    done = json.loads(summary.read_text()) if summary.exists() else None
    info = json.loads(state.read_text())["info"] if state.exists() else None
    if done and info and int(info["epoch"]) > int(done["epochs"]):
        done = None  # finished, then resumed with a larger budget: the state is further along
    history = done["history"] if done else info["history"]
    return {
        "name": run.name,
        "task": cfg["task"],
        "algorithm": cfg["policy"]["name"],
        "seed": cfg["seed"],
        "batch_size": cfg["batch_size"],
        "lr": cfg["lr"],
        "steps": cfg.get("steps"),
        "precision": cfg.get("precision"),
        # the rest of what it trains with, for pairing a bf16 run with its float32 one
        "image_size": cfg.get("image_size"),
        "encoder": cfg["policy"].get("encoder"),
        "crop": cfg["policy"].get("crop"),
        "weight_decay": cfg.get("weight_decay"),
        "lr_schedule": cfg.get("lr_schedule"),
        "adversarial": cfg.get("adversarial"),
        "policy": {k: v for k, v in cfg["policy"].items() if k not in ("name", "crop", "encoder")},
        "eval": cfg["eval"],
        "finished": done is not None,
        "machine": done["machine"] if done else None,
        "history": history,
    }


def _progress(record: dict) -> tuple[int, bool]:
    return record["history"][-1]["step"] if record["history"] else 0, record["finished"]


def _precision(record: dict) -> str:
    return f", {record['precision']}" if record.get("precision") else ""


def _settings(record: dict) -> tuple:
    """What a run trains with, less its name, budget and precision: runs equal in it differ in those only."""
    keys = (
        "task",
        "algorithm",
        "seed",
        "batch_size",
        "lr",
        "policy",
        "eval",
        "image_size",
        "encoder",
        "crop",
    )
    keys += ("weight_decay", "lr_schedule", "adversarial")
    # a record written before it kept the last six cannot be told apart on them: it pairs with nothing
    return tuple(json.dumps(record.get(k, "unknown"), sort_keys=True) for k in keys)


def _precision_pairs(records: list[dict]) -> list[str]:
    """A table per lower-precision run beside the float32 run of the same settings (budget aside): validation
    success, training loss and seconds per gradient step at each validation both reached."""
    lines = []
    for low in (r for r in records if r.get("precision")):
        same = [r for r in records if not r.get("precision") and _settings(r) == _settings(low)]
        if not same:
            continue
        ref = max(same, key=lambda r: r["history"][-1]["step"] if r["history"] else 0)
        mine = {h["step"] // 100: h for h in low["history"] if "val_success" in h}
        theirs = {h["step"] // 100: h for h in ref["history"] if "val_success" in h}

        def per_step(history, upto):  # training seconds per gradient step over the epochs up to ``upto``
            done = [h for h in history if h["step"] <= upto]
            steps = done[-1]["step"] if done else 0
            return sum(h["seconds"] for h in done) / steps if steps else float("nan")

        lines += [
            f"### {low['name']} ({low['precision']}) beside {ref['name']} (float32)",
            "",
            f"| step | validation success, float32 | {low['precision']} | train loss, float32 | "
            f"{low['precision']} | s per step (training), float32 | {low['precision']} |",
            "|---|---|---|---|---|---|---|",
        ]
        for key in sorted(set(mine) & set(theirs)):
            a, b = theirs[key], mine[key]
            lines.append(
                f"| {b['step']} | {a['val_success']:.2f} | {b['val_success']:.2f} | {a['train_loss']:.4f} | "
                f"{b['train_loss']:.4f} | {per_step(ref['history'], a['step']):.3f} | "
                f"{per_step(low['history'], b['step']):.3f} |"
            )
        lines.append("")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", default=RUNS, help="directories of runs (glob patterns too)")
    parser.add_argument("--out", default="docs/results/recipes")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    dirs = [Path(d) for pattern in args.runs for d in sorted(glob.glob(pattern)) if Path(d).is_dir()]
    for run in sorted(r for d in dirs for r in d.iterdir() if r.is_dir()):
        record = read_run(run)
        if record is None:
            continue
        file = out / f"{record['name']}.json"
        if file.exists() and _progress(json.loads(file.read_text())) > _progress(record):
            continue  # the same run seen further along (a stale copy on disk or in an older archive)
        file.write_text(json.dumps(record, indent=1) + "\n")
    # the runs' records (another JSON file there, not a run's, is left out)
    records = [r for r in (json.loads(p.read_text()) for p in sorted(out.glob("*.json"))) if "history" in r]
    lines = []
    for r in records:
        vals = [h for h in r["history"] if "val_success" in h]
        last = r["history"][-1]["step"] if r["history"] else 0
        # a run that will not go on (its training state not kept) says so in its JSON's "stopped"
        state = (
            "finished"
            if r["finished"]
            else f"stopped at {last} steps: {r['stopped']}"
            if r.get("stopped")
            else f"running: {last} steps"
        )
        width = (r.get("policy") or {}).get("rnn_hidden") if r["algorithm"] == "lstm_gmm" else None
        lines += [
            f"### {r['name']} ({r['algorithm']}, batch {r['batch_size']}, lr {r['lr']:g}, budget "
            f"{r['steps']} steps, {r['eval']['episodes']} validation seeds, horizon {r['eval']['horizon']}"
            f"{', padded windows' if (r.get('policy') or {}).get('pad_windows') else ''}"
            f"{f', LSTM {width}' if width else ''}{_precision(r)}; {state})",
            "",
            "| step | validation success | train loss | image reliance |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {h['step']} | {h['val_success']:.2f} | {h['train_loss']:.4f} | "
            f"{h.get('image_reliance', 0):.3f} |"
            for h in vals
        ]
        lines.append("")
    lines += _precision_pairs(records)
    (out / "curves.md").write_text("\n".join(lines))
    if records:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        tasks = sorted({r["task"] for r in records})
        fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
        for ax, task in zip(axes[0], tasks):
            for r in records:
                if r["task"] != task:
                    continue
                vals = [h for h in r["history"] if "val_success" in h]
                ax.plot(
                    [h["step"] for h in vals], [h["val_success"] for h in vals], marker="o", label=r["name"]
                )
            ax.set(title=task, xlabel="gradient steps", ylabel="validation success", ylim=(-0.05, 1.05))
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "curves.png", dpi=110)
    print(f"{len(records)} runs -> {out}")


if __name__ == "__main__":
    main()
