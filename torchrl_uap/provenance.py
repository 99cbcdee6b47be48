"""Where a result was computed: simulations and renderings differ in their last bits across CPUs and library
versions, so a study carried over several machines records which one made each cell, UAP and checkpoint."""

from __future__ import annotations

import functools
import hashlib
import os
import platform

__all__ = ["machine_description", "file_digest"]


@functools.cache
def machine_description() -> str:
    """The host in one line: CPU model, cores, and the torch and MuJoCo versions.

    Examples:
        >>> "cores, torch" in machine_description()
        True
    """
    import mujoco
    import torch

    cpu = ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    cpu = cpu or platform.processor() or platform.machine()
    return f"{cpu}, {os.cpu_count()} cores, torch {torch.__version__}, mujoco {mujoco.__version__}"


def file_digest(path: str | os.PathLike) -> str:
    """Short SHA-256 of a file: what identifies a checkpoint or a perturbation inside a cell's identity."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]
