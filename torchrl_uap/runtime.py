"""Process-wide compute settings of a run: CPU threads, subnormal floats, the device of networks, and the
evaluation mode of networks for a block.

Examples:
    >>> import torch
    >>> with cpu_math(1):
    ...     torch.get_num_threads()
    1
    >>> resolve_device("cpu")
    device(type='cpu')
"""

from __future__ import annotations

import contextlib

from torchrl_uap.errors import ConfigError

__all__ = ["cpu_math", "evaluation_mode", "float32", "resolve_device"]


def _flushing_denormals() -> bool:
    import torch

    return torch.tensor([1e-39]).mul(1.0).item() == 0.0  # 1e-39 is a float32 subnormal: zero when flushed


@contextlib.contextmanager
def evaluation_mode(*modules):
    """Every given module and each of its submodules in evaluation mode inside the block; after it, each back
    in the mode it had. (``module.train(was_training)`` would give a wrapper's mode to everything inside it: a
    wrapper built in the default training mode around a policy in evaluation mode would leave the policy
    training.) Anything that is not a ``torch.nn.Module`` is passed over.

    >>> import torch
    >>> inner = torch.nn.Linear(2, 2).eval()
    >>> outer = torch.nn.Sequential(inner)  # a new wrapper: in training mode
    >>> with evaluation_mode(outer, lambda x: x):
    ...     outer.training, inner.training
    (False, False)
    >>> outer.training, inner.training
    (True, False)
    """
    import torch

    every = {id(m): m for module in modules if isinstance(module, torch.nn.Module) for m in module.modules()}
    modes = {key: m.training for key, m in every.items()}
    for m in every.values():
        m.training = False
    try:
        yield
    finally:
        for key, m in every.items():
            m.training = modes[key]


def float32(*tensors):
    """``(context, tensors as float32)``: a region where autocast (``train_policy precision=bf16``) is off on
    the tensors' device, for what lower precision would round away — a mixture's parameters, a codebook's
    distances, a focal loss's probabilities; outside autocast it changes nothing.

    >>> import torch
    >>> with torch.autocast("cpu", dtype=torch.bfloat16):
    ...     region, (x,) = float32(torch.ones(2, 3))
    ...     with region:
    ...         y = torch.nn.functional.linear(x, torch.ones(4, 3))
    >>> y.dtype
    torch.float32
    """
    import torch

    device = tensors[0].device.type if tensors else "cpu"
    return torch.autocast(device, enabled=False), tuple(t.float() for t in tensors)


@contextlib.contextmanager
def cpu_math(num_threads: int):
    """Run the block on ``num_threads`` CPU threads with subnormal floats flushed to zero; both are put
    back as they were on exit (they are process-wide: a test or caller in the same process is not left
    in flush-to-zero mode).

    Trained networks carry tiny activations and gradients; computing on subnormals made a trained Can IBC
    step 3.7x slower on an Intel Xeon (``benchmarks/bench_denormals.py``). Flushing changes results only in
    values below ~1e-38.

    >>> import torch
    >>> with cpu_math(1):
    ...     torch.tensor([1e-39]).mul(1.0).item()
    0.0
    >>> torch.tensor([1e-39]).mul(1.0).item() > 0
    True
    """
    import numpy as np
    import torch

    for dtype in (
        np.float16,
        np.float32,
        np.float64,
    ):  # numpy caches these; met first while flushing, it warns
        np.finfo(dtype)
    threads, flushing = torch.get_num_threads(), _flushing_denormals()
    torch.set_num_threads(int(num_threads))
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(flushing)
        torch.set_num_threads(threads)


def resolve_device(name: str | None):
    """The torch device of a ``device`` option: ``cpu``, ``cuda``, ``cuda:K`` or ``auto`` (a GPU when
    there is one). Networks and batches go there; simulation and perturbations stay on the CPU."""
    import torch

    name = "auto" if name is None else str(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as err:
        raise ConfigError(
            f"device={name!r} is not a torch device ({err}); use device=cpu, cuda or auto."
        ) from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={name} but torch sees no CUDA GPU: use device=cpu or device=auto.")
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"device={name!r}: only cpu and cuda are supported; use device=cpu, cuda or auto.")
    return device
