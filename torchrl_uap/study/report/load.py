"""Loading the study's stored results for the report: the complete cells of a task (memory-mapped or
archived), less those computed on inputs the study no longer holds, the experiments' manifests, and which
cells the runner was meant to run (policy seeds below the floor, algorithms kept at their first seed). Also
the algorithms' table names (:data:`DISPLAY`). Everything else in the report reads the cells through these;
nothing here judges or draws.
"""

from __future__ import annotations

import collections
import json
import logging
import statistics
from collections.abc import Sequence
from pathlib import Path

__all__ = ["DISPLAY", "load_cells", "drop_stale"]

log = logging.getLogger(__name__)


#: table names of the algorithms (others appear under their registry name)
DISPLAY = {
    "bc": "Vanilla BC",
    "lstm_gmm": "LSTM-GMM",
    "ibc": "IBC",
    "dp": "DP",
    "vqbet": "VQ-BeT",
    "random": "Random",
    "clean": "Clean",
}


def _display(name: str) -> str:
    return DISPLAY.get(name, name)


def load_cells(root: str | Path, task: str) -> dict[tuple, dict]:
    """Every complete cell of ``task``: ``{cell fields as a tuple: {"success", "failed", "path", …}}``.

    Reads the memory-mapped cells under ``<root>/<task>/cells/`` and, for cells not stored there, the
    archived ones of ``<root>/<task>/cells.jsonl`` (:mod:`~torchrl_uap.study.archive`; their
    ``path`` is ``None``: no episode images).
    """
    from tensordict import TensorDict

    from torchrl_uap.rundirs import is_replacement
    from torchrl_uap.study.archive import read_archive

    out = {}
    cells = Path(root) / task / "cells"
    for path in sorted(cells.iterdir()) if cells.is_dir() else []:
        if is_replacement(path):  # a version a write leaves beside the cell it replaces
            continue
        if not (path / "COMPLETE").exists() or not (path / "identity.json").exists():
            continue
        ident = json.loads((path / "identity.json").read_text())
        try:
            res = TensorDict.load_memmap(path)
        except Exception as err:  # noqa: BLE001 - a damaged cell is reported missing, the rest still renders
            log.warning(f"{path}: unreadable ({type(err).__name__}), left out of the report")
            continue
        machine = res.get_non_tensor("machine") if "machine" in res.keys() else None
        out[_key(ident["cell"])] = _entry(
            ident, {k: res[k].tolist() for k in ("seed", "success", "failed", "seconds")}, path, machine
        )
    for record in read_archive(root, task):
        out.setdefault(
            _key(record["identity"]["cell"]),
            _entry(record["identity"], record["episodes"], None, record.get("machine")),
        )
    return out


def _entry(ident: dict, episodes: dict, path: Path | None, machine: str | None) -> dict:
    success = [float(s) for s in episodes["success"]]
    return {
        **ident["cell"],
        "success": statistics.fmean(success),
        "failed": int(sum(episodes["failed"])),
        "path": path,
        "seconds": float(sum(episodes["seconds"])),
        "encoder": ident.get("encoder"),
        "by_seed": dict(zip(episodes["seed"], success)),
        "machine": machine,
        "inputs": ident.get("inputs", {}),
    }


def drop_stale(
    cells: dict[tuple, dict], root: str | Path, task: str, policies: str | Path = "runs/policies"
) -> int:
    """Remove from ``cells`` (of :func:`load_cells`) those computed on other inputs than the study holds now
    — a checkpoint retrained, a UAP crafted again — as the runner does (it computes them afresh); returns how
    many.

    A cell's inputs are named by their :func:`~torchrl_uap.rundirs.input_parts`
    (``<run>/best/model.safetensors``, ``uaps/<name>/uap.safetensors``) and compared with the digests of the
    checkpoints under ``policies`` (an archive: those its ``policies/<run>/digest`` records) and of the UAPs
    under ``<root>/<task>/uaps``. An input that is in neither place cannot be judged, and the cell is kept. A
    UAP's cells are also stale when its source checkpoint holds other weights than the UAP was crafted on
    (its ``config.json``): the runner refuses such a UAP until it is crafted again.
    """
    from torchrl_uap.rundirs import file_digest, input_parts
    from torchrl_uap.study.archive import recorded_digests

    root, known = Path(root), {}

    def current(path: str) -> str | None:
        key = input_parts(path)
        if key not in known:
            records = root / task / "policies"
            if key[0] == "uaps":
                file = root / task / "uaps" / key[1] / key[2]
                known[key] = file_digest(file) if file.exists() else None
            elif records.is_dir():  # an archive: the weights digest its record holds
                known[key] = next(
                    (
                        d
                        for f, d in recorded_digests(records / key[0]).items()
                        if f.endswith("model.safetensors")
                    ),
                    None,
                )
            else:
                file = Path(policies) / Path(*key)
                known[key] = file_digest(file) if file.exists() else None
        return known[key]

    sources = {}

    def source_changed(path: str) -> bool:  # a UAP crafted on weights its source no longer holds
        key = input_parts(path)
        if key[0] != "uaps":
            return False
        if key not in sources:
            config = root / task / "uaps" / key[1] / "config.json"
            made = json.loads(config.read_text()) if config.exists() else {}
            weights = Path(made.get("checkpoint", "")) / "model.safetensors"
            now = current(str(weights)) if "checkpoint" in made else None
            sources[key] = now is not None and made.get("weights") not in (None, now)
        return sources[key]

    stale = [
        k
        for k, c in cells.items()
        if any(current(p) not in (None, d) or source_changed(p) for p, d in c["inputs"].items())
    ]
    for k in stale:
        del cells[k]
    return len(stale)


def _machines(machines: Sequence[str | None], what: str) -> str:
    """``"<machine> (n <what>s); …; not recorded (k)"``, most frequent first (``what`` singular: one cell)."""
    counts = collections.Counter(m or "not recorded" for m in machines)
    return "; ".join(f"{m} ({n} {what}{'s' * (n != 1)})" for m, n in counts.most_common())


def _key(c: dict) -> tuple:
    return (
        c["attacker"],
        c["source_seed"],
        c["target"],
        c["target_seed"],
        float(c["eps255"]),
        int(c["episodes"]),
        int(c["horizon"]),
    )


def _not_attacked(m: dict, cells: dict) -> dict[tuple[str, int], float]:
    """``{(algorithm, seed): clean success}`` of the manifest's policy seeds the runner does not attack: clean
    success (the stored clean cell with the most episodes, the runner's rule) below its
    ``min_clean_success``."""
    floor, h = m.get("min_clean_success"), int(m["profile"]["horizon"])
    if floor is None:
        return {}
    clean = {}
    for k, c in cells.items():
        if k[0] == "clean" and k[6] == h and k[5] >= clean.get((k[2], k[3]), (0, 0.0))[0]:
            clean[(k[2], k[3])] = (k[5], c["success"])
    return {
        (a, s): clean[(a, s)][1]
        for a in m["algorithms"]
        for s in m["train_seeds"]
        if (a, s) in clean and clean[(a, s)][1] < floor
    }


def _narrowed(m: dict, weak: dict) -> dict[str, int]:
    """``{algorithm: its first training seed}`` of the algorithms the runner keeps at that seed: the
    manifest's ``widen_below_floor`` is false and that seed is ``weak`` (:func:`_not_attacked`)."""
    first = m["train_seeds"][0]
    return (
        {} if m.get("widen_below_floor", True) else {a: first for a in m["algorithms"] if (a, first) in weak}
    )


def _planned(cells: dict, keys: list[tuple], weak: dict, narrow: dict | None = None) -> list[tuple]:
    """``keys`` less the cells not run because they perturb, or attack with, a ``weak`` policy seed, or any
    seed but the first of a ``narrow`` algorithm (:func:`_narrowed`) — each kept if stored anyway."""
    narrow = narrow or {}

    def other_seed(algo: str, seed: int | None) -> bool:
        return seed is not None and algo in narrow and seed != narrow[algo]

    return [
        k
        for k in keys
        if k in cells
        or (
            not other_seed(k[2], k[3])
            and not other_seed(k[0], k[1])
            and (k[0] == "clean" or ((k[2], k[3]) not in weak and (k[1] is None or (k[0], k[1]) not in weak)))
        )
    ]


def _clean_on(cells: dict, target: str, seed: int, episodes: int, horizon: int) -> dict[int, float] | None:
    """Clean success of ``target`` seed ``seed`` on each of the first ``episodes`` test seeds, ``{test seed:
    success}``, read from any stored clean cell that ran them all (e.g. the white-box 50-episode cell): the
    paired reference of a cell with fewer episodes."""
    from torchrl_uap.collectors import test_seeds

    wanted = test_seeds(episodes)
    for k, c in cells.items():
        if (
            k[0] == "clean"
            and k[2] == target
            and k[3] == seed
            and k[6] == horizon
            and all(s in c["by_seed"] for s in wanted)
        ):
            return {s: float(c["by_seed"][s]) for s in wanted}
    return None


def _manifest(root: Path, task: str, name: str) -> dict | None:
    path = root / task / "manifests" / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _episodes(root: Path, tasks: list[str]) -> dict[str, int]:
    """Episodes per cell of Table I and Table II, from the tasks' manifests (the smallest where tasks
    differ)."""
    out = {}
    for table, name in (("Table I", "whitebox"), ("Table II", "transfer")):
        ns = [int(m["experiment"]["episodes"]) for t in tasks if (m := _manifest(root, t, name))]
        if ns:
            out[table] = min(ns)
    return out
