"""The universal adversarial perturbation as a learnable TensorDict transform.

One perturbation δ per camera (``[3, H, W]``), in [0, 1] pixel space, ‖δ‖∞ ≤ ε. The same instance
serves offline batches (:meth:`UAPTransform.forward`, differentiable w.r.t. δ) and rollouts inside
``TransformedEnv(env, uap)`` (``_call``/``_reset``, under ``no_grad``). Images arriving as uint8
HWC (the env, the datasets) are converted to float CHW in [0, 1] first, so a perturbation smaller
than 1/255 is never quantised away; the output is ``clip(s + δ, 0, 1)``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import Transform

from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.encoders import to_float_chw

__all__ = ["UAPTransform", "RandomPerturbation", "DEFAULT_EPS"]

#: the paper's budget, 16/255, in [0, 1] pixel space
DEFAULT_EPS = 16.0 / 255.0


def _name(key: NestedKey) -> str:
    return "__".join(key) if isinstance(key, tuple) else str(key)


def _key(name: str) -> NestedKey:
    parts = tuple(name.split("__"))
    return parts if len(parts) > 1 else parts[0]


def float_chw_spec(spec) -> Bounded:
    """The spec of an image after a perturbation: float CHW in [0, 1], whether it came as uint8 HWC or float
    CHW."""
    h, w, c = (
        spec.shape[-3:] if spec.dtype == torch.uint8 else (spec.shape[-2], spec.shape[-1], spec.shape[-3])
    )
    return Bounded(0.0, 1.0, shape=(*spec.shape[:-3], c, h, w), dtype=torch.float32, device=spec.device)


def _check_eps(eps: float) -> float:
    eps = float(eps)
    if not 0.0 < eps <= 1.0:
        raise ConfigError(
            f"eps must be in (0, 1] ([0, 1] pixel space; 16/255 = 0.0627 in the paper), got {eps}."
        )
    return eps


class UAPTransform(Transform):
    """A universal perturbation added to camera images: ``clip(s + δ, 0, 1)`` with ``|δ| ≤ ε``.

    Args:
        in_keys: image keys to perturb; by default every ``("pixels", camera)`` entry found in the
            parent env's observation spec (or in the first batch it sees).
        eps: L∞ budget in [0, 1] pixel space (default 16/255).
        image_shape: ``(3, H, W)`` of every perturbed image, if known; otherwise δ is created on
            first use (from the spec or the first batch), zero-initialised.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> uap = UAPTransform(eps=8 / 255)
        >>> td = TensorDict({("pixels", "agentview"): torch.full((2, 4, 4, 3), 128, dtype=torch.uint8)}, [2])
        >>> out = uap(td)
        >>> out["pixels", "agentview"].shape, out["pixels", "agentview"].dtype
        (torch.Size([2, 3, 4, 4]), torch.float32)
        >>> with torch.no_grad():
        ...     _ = uap.delta[("pixels", "agentview")].fill_(1.0)
        >>> uap.project_()
        >>> round(float(uap(td)["pixels", "agentview"].detach().max()) * 255, 3)  # 128/255 + ε
        136.0
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey] | None = None,
        eps: float = DEFAULT_EPS,
        *,
        image_shape: Sequence[int] | None = None,
    ):
        keys = [tuple(k) if isinstance(k, (list, tuple)) else k for k in (in_keys or [])]
        super().__init__(in_keys=keys, out_keys=keys)
        self.eps = _check_eps(eps)
        self.params = nn.ParameterDict()
        if image_shape is not None:
            for key in keys:
                self._ensure(key, tuple(image_shape))

    # ------------------------------------------------------------------ δ
    @property
    def delta(self) -> dict[NestedKey, nn.Parameter]:
        """δ per image key (views of the parameters: edit in place, under ``no_grad``)."""
        return {_key(name): p for name, p in self.params.items()}

    def _ensure(self, key: NestedKey, shape: tuple[int, ...]) -> nn.Parameter:
        name = _name(key)
        if len(shape) != 3 or shape[0] != 3:
            raise ConfigError(f"perturbation of {key} must be [3, H, W], got {list(shape)}.")
        if name not in self.params:
            device = next(iter(self.params.values())).device if len(self.params) else None
            self.params[name] = nn.Parameter(torch.zeros(shape, device=device))
        elif tuple(self.params[name].shape) != tuple(shape):
            raise ConfigError(
                f"perturbation of {key} is {list(self.params[name].shape)} but the images are {list(shape)}: "
                "craft it at this image size."
            )
        return self.params[name]

    @torch.no_grad()
    def project_(self) -> None:
        """Clamp every δ into ``[-ε, ε]``."""
        for p in self.params.values():
            p.clamp_(-self.eps, self.eps)

    @torch.no_grad()
    def zero_(self) -> None:
        for p in self.params.values():
            p.zero_()

    def linf(self) -> float:
        return max((float(p.detach().abs().max()) for p in self.params.values()), default=0.0)

    # ------------------------------------------------------------------ keys
    def _discover(self, keys) -> None:
        if self.in_keys:
            return
        found = [k for k in keys if isinstance(k, tuple) and len(k) == 2 and k[0] == "pixels"]
        if not found:
            raise ConfigError(
                "UAPTransform found no ('pixels', camera) images to perturb: pass in_keys=[...]."
            )
        self.in_keys = found
        self.out_keys = list(found)

    # ------------------------------------------------------------------ application
    def perturb(self, key: NestedKey, image: torch.Tensor) -> torch.Tensor:
        """``clip(image + δ, 0, 1)`` for one key (uint8 HWC or float CHW in)."""
        image = to_float_chw(image)
        delta = self._ensure(key, tuple(image.shape[-3:]))
        return (image + delta.to(image.device, image.dtype)).clamp(0.0, 1.0)

    @property
    def perturb_draws(self) -> bool:
        """Whether :meth:`perturb` draws at random (each call its own draw): an average over draws then
        perturbs once per draw. δ added as it stands draws nothing."""
        return False

    def delta_gradient(self, key: NestedKey, grad: torch.Tensor) -> torch.Tensor:
        """The gradient w.r.t. δ from that w.r.t. the perturbed images of ``key`` (``[..., 3, H, W]``):
        summed over the samples, as Algorithm 1 accumulates it (δ is added to every image alike)."""
        return grad.reshape(-1, *grad.shape[-3:]).sum(0)

    def _perturb_td(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._discover(list(tensordict.keys(True, True)))
        for key in self.in_keys:
            if key not in tensordict.keys(True, True):
                raise ConfigError(
                    f"UAPTransform: no image {key} in the data; available "
                    f"{sorted(str(k) for k in tensordict.keys(True, True) if isinstance(k, tuple))}."
                )
            tensordict.set(key, self.perturb(key, tensordict.get(key)))
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Differentiable application to an offline batch (gradients reach δ)."""
        return self._perturb_td(tensordict)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        with torch.no_grad():  # inside envs (and env workers) never build a graph
            return self._perturb_td(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        keys = list(observation_spec.keys(True, True))
        self._discover(keys)
        for key in self.in_keys:
            if key not in keys:
                raise ConfigError(
                    f"UAPTransform: the env has no image {key}; its images are "
                    f"{[k for k in keys if isinstance(k, tuple) and k[0] == 'pixels']}."
                )
            observation_spec[key] = float_chw_spec(observation_spec[key])
            self._ensure(key, tuple(observation_spec[key].shape[-3:]))
        return observation_spec

    # ------------------------------------------------------------------ sharing, persistence
    def clone(self) -> UAPTransform:
        """A new transform (attachable to another env) sharing this one's δ parameters."""
        other = type(self).__new__(type(self))
        Transform.__init__(other, in_keys=list(self.in_keys), out_keys=list(self.out_keys))
        other.eps = self.eps
        other.params = self.params
        return other

    def save(self, path: str | os.PathLike, **metadata) -> Path:
        """Write δ (safetensors) with ε and the keys in the file's metadata (atomically: a new file or the
        old one)."""
        from safetensors.torch import save_file

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        keys = [list(k) if isinstance(k, tuple) else k for k in self.in_keys]
        meta = {"eps": repr(self.eps), "keys": json.dumps(keys)}
        meta.update({k: json.dumps(v) for k, v in metadata.items()})
        tmp = path.with_name(f".{path.name}.tmp")  # a killed write never leaves a truncated file at ``path``
        save_file({n: p.detach().cpu().contiguous() for n, p in self.params.items()}, str(tmp), metadata=meta)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> UAPTransform:
        """Rebuild a perturbation written by :meth:`save` (a :class:`~torchrl_uap.transforms.PatchUAP` where
        the file holds a patch)."""
        uap = UAPTransform._read(path)
        if "patch" in uap.metadata:
            from torchrl_uap.transforms.patch import PatchUAP

            return PatchUAP.from_plain(uap)
        if cls is not UAPTransform:
            raise ConfigError(
                f"{path} holds a perturbation, not a {cls.__name__}: load it with UAPTransform.load."
            )
        return uap

    @classmethod
    def _read(cls, path: str | os.PathLike) -> UAPTransform:
        from safetensors import safe_open

        path = Path(path)
        if not path.exists():
            raise ConfigError(
                f"perturbation file {path} does not exist (train_uap.py writes uap.safetensors)."
            )
        try:
            with safe_open(str(path), framework="pt") as f:
                meta = f.metadata() or {}
                tensors = {name: f.get_tensor(name) for name in f.keys()}
        except Exception as err:  # safetensors raises several types for a bad header
            raise ConfigError(
                f"{path} is not a safetensors perturbation file ({type(err).__name__})."
            ) from None
        if "eps" not in meta:
            raise ConfigError(f"{path} has no 'eps' metadata: not written by UAPTransform.save.")
        keys = [tuple(k) if isinstance(k, list) else k for k in json.loads(meta.get("keys", "[]"))] or [
            _key(n) for n in tensors
        ]
        uap = cls(keys, eps=float(meta["eps"]))
        for name, tensor in tensors.items():
            uap._ensure(_key(name), tuple(tensor.shape))
            with torch.no_grad():
                uap.params[name].copy_(tensor)
        if uap.linf() > uap.eps + 1e-6:
            raise ConfigError(f"{path}: |δ| = {uap.linf():.4f} exceeds its own eps {uap.eps:.4f}.")
        uap.metadata = {k: json.loads(v) for k, v in meta.items() if k not in ("eps", "keys")}
        return uap


class RandomPerturbation(UAPTransform):
    """Random-noise baseline: δ uniform in ``[-ε, ε]`` per camera, drawn anew at every reset.

    The draw is seeded by the episode's ``"episode_seed"`` (written by
    :class:`~torchrl_uap.transforms.EpisodeSeeds` earlier in the chain), so evaluation seed ``s``
    always sees the same noise; without a seed a private generator is used.

    Examples:
        >>> from torchrl.envs import Compose, TransformedEnv
        >>> from torchrl_uap.envs import RobosuiteEnv
        >>> from torchrl_uap.transforms import EpisodeSeeds
        >>> env = TransformedEnv(RobosuiteEnv("lift", image_size=16, cameras=("agentview",)),
        ...                      Compose(EpisodeSeeds([3, 3]), RandomPerturbation(eps=0.1)))
        >>> a, b = env.reset()["pixels", "agentview"], env.reset()["pixels", "agentview"]
        >>> bool((a == b).all()), a.dtype
        (True, torch.float32)
    """

    def __init__(
        self, in_keys=None, eps: float = DEFAULT_EPS, *, image_shape=None, seed_key: str = "episode_seed"
    ):
        super().__init__(in_keys, eps, image_shape=image_shape)
        self.seed_key = seed_key
        self._generator = torch.Generator().manual_seed(0)

    def clone(self) -> RandomPerturbation:
        other = super().clone()
        other.seed_key, other._generator = self.seed_key, self._generator
        return other

    @torch.no_grad()
    def resample(self, seed: int | None = None) -> None:
        gen = torch.Generator().manual_seed(int(seed)) if seed is not None and seed >= 0 else self._generator
        for name in sorted(self.params):
            p = self.params[name]
            p.copy_((torch.rand(p.shape, generator=gen) * 2 - 1) * self.eps)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        self._discover(list(tensordict_reset.keys(True, True)))
        for key in self.in_keys:  # make sure δ exists before drawing it
            self._ensure(key, tuple(to_float_chw(tensordict_reset.get(key)).shape[-3:]))
        seed = tensordict_reset.get(self.seed_key, None)
        self.resample(int(seed.reshape(-1)[0]) if seed is not None else None)
        return self._call(tensordict_reset)
