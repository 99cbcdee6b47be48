"""Where datasets live, so that later steps find them by task name."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["data_root", "default_demo_path"]


def data_root() -> Path:
    """Root of generated data: ``$TORCHRL_UAP_DATA``, else ``./data`` (git-ignored)."""
    return Path(os.environ.get("TORCHRL_UAP_DATA", "data"))


def default_demo_path(task: str, image_size: int = 84) -> Path:
    """``<data_root>/demos/<task>_<size>px.hdf5`` — the file ``collect_demos`` writes by default."""
    return data_root() / "demos" / f"{task}_{int(image_size)}px.hdf5"
