"""The package must make any user import order safe before the first MuJoCo render.

A CUDA build of torch brings triton, whose bundled LLVM segfaults when it is loaded after Mesa's
llvmpipe made a GL context. Each case runs in a fresh interpreter, as a user's script would.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

RENDER = """
from torchrl_uap.envs import RobosuiteEnv
env = RobosuiteEnv("lift", image_size=16, cameras=("agentview",), horizon=2)
td = env.reset()
assert td["pixels", "agentview"].float().mean() > 10, "black frame"
"""

CASES = {
    "package_first": "import torchrl_uap\n" + RENDER + "import torchvision.models\nimport torch.nn\n",
    "robosuite_first": "import robosuite\nimport mujoco\nimport torchrl_uap\n" + RENDER + "import torchvision\n",
    "late_triton": RENDER + "import importlib.util\nif importlib.util.find_spec('triton'):\n    import triton\n",
    "late_torchvision_ops": RENDER + "from torchvision.models import resnet18\nresnet18(weights=None)\n",
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_import_order_is_safe(name):
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(CASES[name]) + "\nprint('ok')"],
        capture_output=True, text=True, env=env, timeout=300,
    )
    assert proc.returncode == 0, f"{name}: rc={proc.returncode}\n{proc.stderr[-2000:]}"
    assert proc.stdout.strip().endswith("ok")


def test_mujoco_gl_defaults_to_egl_but_respects_the_user():
    code = "import torchrl_uap, os; print(os.environ['MUJOCO_GL'])"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "egl"
    env["MUJOCO_GL"] = "osmesa"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "osmesa"
