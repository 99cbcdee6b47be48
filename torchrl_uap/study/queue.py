"""The study's work queue: dry-run listings, deadlines, how many new results a run may make, and whether a
training run is still going."""

from __future__ import annotations

import datetime
import json
import logging
import os
import time
from collections.abc import Sequence
from pathlib import Path

from torchrl_uap.errors import ConfigError

__all__ = [
    "print_dry_run",
    "training_in_progress",
    "seconds_left",
    "max_new",
    "limit_reached",
    "estimate_minutes",
]

log = logging.getLogger(__name__)


def print_dry_run(status: dict[str, tuple[str, str]], states: Sequence[str]) -> dict[str, int]:
    """Log a dry run's ``<state> <name> (why)`` lines (INFO); returns how many entries are in each of
    ``states``."""
    for name, (state, why) in status.items():
        log.info(f"{state:8s} {name}" + (f" ({why})" if why else ""))
    return {k: sum(state == k for state, _ in status.values()) for k in states}


def training_in_progress(run_dir: str | os.PathLike) -> bool:
    """Whether the ``train_policy`` run in ``run_dir`` has epochs after its last finish: it is training
    right now, or was stopped before its last epoch (its ``best`` may still change)."""
    from torchrl_uap.rundirs import interrupted_write

    run_dir = Path(run_dir)
    state = run_dir / "last" / "state.json"
    if not state.exists():  # a train_policy run caught while (or killed while) replacing its state, or none
        return interrupted_write(run_dir / "last")  # (a committed checkpoint, say)
    try:
        last = int(json.loads(state.read_text())["info"]["epoch"])
    except OSError:
        return True  # replaced while read: it is training right now
    try:
        finished = int(json.loads((run_dir / "summary.json").read_text())["epochs"])
    except (OSError, ValueError, KeyError):
        return True
    return last > finished


def seconds_left(deadline) -> float | None:
    """Seconds until ``deadline`` (an ISO 8601 time; without a zone, local time), ``None`` for none."""
    if deadline in (None, ""):
        return None
    try:
        when = datetime.datetime.fromisoformat(str(deadline))
    except ValueError:
        raise ConfigError(
            f"deadline={deadline!r} is not an ISO 8601 time: use e.g. deadline=2026-12-15T06:20:00+00:00 "
            "(`date -Iseconds -d '+150 min'` prints one) or deadline=null."
        ) from None
    return when.timestamp() - time.time()


def max_new(cfg) -> int | None:
    """``cfg.max_new``: how many new cells (``experiment=train``: checkpoints) a run computes before it
    returns; ``None`` for all. A worker that reruns its experiments after each one takes a checkpoint trained
    meanwhile first."""
    limit = cfg.get("max_new")
    if limit is None:
        return None
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ConfigError(
            f"max_new={limit!r} is not a positive whole number: use e.g. max_new=1 (one new cell, "
            "then return) or max_new=null (all)."
        )
    return limit


def limit_reached(limit: int | None, new: Sequence) -> bool:
    """Whether the run has computed its ``max_new`` (:func:`max_new`) new results ``new``."""
    return limit is not None and len(new) >= limit


def estimate_minutes(profile, key: str, task: str, algo: str, *, per_task: bool = True) -> float | None:
    """The profile's deadline estimate ``profile[key][algo]`` (minutes, measured on Lift: ``train_minutes`` or
    ``craft_minutes``) times its ``task_cost[task]`` (1 where it names none; not with ``per_task=False``: a
    budget in gradient steps, which cost the same on every task); ``None`` where it has no such entry."""
    minutes = (profile.get(key) or {}).get(algo)
    if minutes is None:
        return None
    scale = float((profile.get("task_cost") or {}).get(task, 1.0)) if per_task else 1.0
    return float(minutes) * scale
