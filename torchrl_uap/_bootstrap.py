"""Process-level set-up that must happen before the first MuJoCo render.

Two facts of this stack shape the order of imports:

* robosuite picks its GL back end from ``MUJOCO_GL`` when it is imported; headless machines need
  ``egl`` (or ``osmesa``), so it becomes the default when the user has not chosen one.
* The CUDA build of torch pulls in triton, which bundles its own LLVM. Loading it *after* Mesa's
  llvmpipe has created a GL context segfaults. Importing torch, torchvision and triton here, from
  the package ``__init__``, makes every later import order safe.
"""

from __future__ import annotations

import importlib.util
import logging
import os

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    # robosuite/PyOpenGL read this one; keep them consistent unless the user set it.
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
# Software rendering at small sizes is single-threaded-bound: more llvmpipe threads only contend.
os.environ.setdefault("LP_NUM_THREADS", "1")

import torch  # noqa: E402,F401
import torchvision  # noqa: E402,F401

if importlib.util.find_spec("triton") is not None:  # CUDA builds of torch only
    try:
        import triton  # noqa: F401
    except Exception:  # pragma: no cover - a broken triton must not break the CPU path
        pass

# PyOpenGL announces at INFO that an optional accelerator is missing; under Hydra's logging that
# line lands in every run's output.
logging.getLogger("OpenGL").setLevel(logging.WARNING)

__all__: list[str] = []
