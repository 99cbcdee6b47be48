"""Run directories that survive kills: a rerun must continue the same run, never a different one."""

from __future__ import annotations

import json
from pathlib import Path

from torchrl_uap.errors import ConfigError

__all__ = ["claim_run_dir"]


def claim_run_dir(cfg_file: Path, settings: dict, *, resuming: bool, ignore: tuple[str, ...], what: str) -> None:
    """Write ``settings`` to ``cfg_file``; if a run is being resumed there, refuse other settings.

    Keys in ``ignore`` (progress bars, thread counts, evaluation budgets) may change between reruns.
    """
    if cfg_file.exists() and resuming:
        old = json.loads(cfg_file.read_text())
        changed = sorted(k for k in set(old) | set(settings) if k not in ignore and old.get(k) != settings.get(k))
        if changed:
            raise ConfigError(
                f"{cfg_file.parent} holds {what} with different settings ({', '.join(changed)}): "
                "pick another directory or delete it to start over."
            )
    cfg_file.parent.mkdir(parents=True, exist_ok=True)
    cfg_file.write_text(json.dumps(settings, indent=2))
