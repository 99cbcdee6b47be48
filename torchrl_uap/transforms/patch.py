"""A universal adversarial patch: unbounded pixels inside a k×k square per camera, the physically realisable
kind.

:class:`PatchUAP` is a :class:`~torchrl_uap.transforms.UAPTransform` whose perturbation is the patch itself
(``[3, k, k]`` in [0, 1]) pasted over the image — at a fixed place, or at a random place drawn per episode in
the env (seeded by ``"episode_seed"``) and per sample while it is crafted (one place for every frame
of a sample's window), so that Algorithm 1 with it
optimises the expectation over places (EOT). Everything outside the square is the image as it was.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn

from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.encoders import to_float_chw
from torchrl_uap.transforms.uap import UAPTransform, _key, _name

__all__ = ["PatchUAP"]


class PatchUAP(UAPTransform):
    """A ``size``×``size`` patch of free pixels per camera, pasted at ``place`` (``(row, col)`` of its
    top-left corner) or, with ``place="random"``, at a place drawn per episode (env) and per sample (offline
    batches).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> patch = PatchUAP([("pixels", "agentview")], size=2, place=(1, 1))
        >>> td = TensorDict({("pixels", "agentview"): torch.zeros(1, 4, 4, 3, dtype=torch.uint8)}, [1])
        >>> patch(td)["pixels", "agentview"][0, 0].tolist()   # the patch starts gray (0.5): δ "= 0"
        [[0.0, 0.0, 0.0, 0.0], [0.0, 0.5, 0.5, 0.0], [0.0, 0.5, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0]]
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey] | None = None,
        size: int = 8,
        *,
        place: tuple[int, int] | str = (0, 0),
        image_shape: Sequence[int] | None = None,
        seed_key: str = "episode_seed",
    ):
        super().__init__(in_keys, eps=1.0)
        if int(size) < 1:
            raise ConfigError(f"PatchUAP(size={size}): the patch side must be >= 1 pixel.")
        if place != "random" and not (
            isinstance(place, (tuple, list)) and len(place) == 2 and all(int(v) >= 0 for v in place)
        ):
            raise ConfigError(
                f"PatchUAP(place={place!r}): give (row, col) of its top-left corner, or 'random'."
            )
        self.size, self.place, self.seed_key = (
            int(size),
            place if place == "random" else tuple(place),
            seed_key,
        )
        self._images: dict[str, tuple[int, ...]] = {}
        self._episode_places: dict[str, tuple[int, int]] = {}
        self._last_places: dict[str, list[tuple[int, int]]] = {}
        self._generator = torch.Generator().manual_seed(0)  # offline places: part of a craft's random state
        self.in_env = False
        if image_shape is not None:
            for key in self.in_keys:
                self._ensure(key, tuple(image_shape))

    @property
    def generator(self) -> torch.Generator:
        """What the offline places (one per sample while crafted, EOT over places) are drawn from: saved and
        restored with a resumed craft's random state, so that it draws the places a whole run would."""
        return self._generator

    # ------------------------------------------------------------------ the patch
    def _ensure(self, key: NestedKey, shape: tuple[int, ...]) -> nn.Parameter:
        name = _name(key)
        if len(shape) != 3 or shape[0] != 3:
            raise ConfigError(f"images of {key} must be [3, H, W], got {list(shape)}.")
        k = self.size
        if shape[1] < k or shape[2] < k:
            raise ConfigError(f"a {k}x{k} patch does not fit the {shape[1]}x{shape[2]} images of {key}.")
        if self.place != "random" and (self.place[0] + k > shape[1] or self.place[1] + k > shape[2]):
            raise ConfigError(
                f"a {k}x{k} patch at {self.place} leaves the {shape[1]}x{shape[2]} images of {key}."
            )
        if name in self._images and self._images[name] != tuple(shape):
            raise ConfigError(
                f"the patch of {key} was placed on {list(self._images[name])} images, not {list(shape)}."
            )
        self._images[name] = tuple(shape)
        if name not in self.params:
            self.params[name] = nn.Parameter(torch.full((3, k, k), 0.5))
        return self.params[name]

    @torch.no_grad()
    def project_(self) -> None:
        """Clamp every patch into [0, 1] (unbounded otherwise)."""
        for p in self.params.values():
            p.clamp_(0.0, 1.0)

    @torch.no_grad()
    def zero_(self) -> None:
        """The neutral start of Algorithm 1: a gray patch."""
        for p in self.params.values():
            p.fill_(0.5)

    def mask(
        self, key: NestedKey, image_shape: Sequence[int], place: tuple[int, int] | None = None
    ) -> torch.Tensor:
        """``[H, W]`` bool: the pixels the patch covers at ``place`` (default: its fixed place)."""
        r, c = place if place is not None else self.place
        m = torch.zeros(tuple(image_shape)[-2:], dtype=torch.bool)
        m[r : r + self.size, c : c + self.size] = True
        return m

    # ------------------------------------------------------------------ placing it
    def _draw_place(self, shape: tuple[int, ...], generator: torch.Generator) -> tuple[int, int]:
        k = self.size
        r = int(torch.randint(0, shape[1] - k + 1, (1,), generator=generator))
        c = int(torch.randint(0, shape[2] - k + 1, (1,), generator=generator))
        return r, c

    def _places(
        self, key: NestedKey, leading: tuple[int, ...], shape: tuple[int, ...]
    ) -> list[tuple[int, int]]:
        """One place per image of a batch of ``leading`` images (``[B]`` or ``[B, T]``), flattened."""
        name = _name(key)
        n = math.prod(leading)
        if self.place != "random":
            return [self.place] * n
        if self.in_env and name in self._episode_places:  # one place for the whole episode
            return [self._episode_places[name]] * n
        # offline: one place per sample (EOT over places), the same for every frame of a sample's window, as
        # in an episode, where the patch stays put
        samples, per = (leading[0], math.prod(leading[1:])) if leading else (1, 1)
        return [place for _ in range(samples) for place in [self._draw_place(shape, self._generator)] * per]

    def perturb(self, key: NestedKey, image: torch.Tensor) -> torch.Tensor:
        image = to_float_chw(image)
        shape = tuple(image.shape[-3:])
        patch = self._ensure(key, shape).to(image.device, image.dtype)
        flat = image.reshape(-1, *shape)
        places = self._places(key, tuple(image.shape[:-3]), shape)
        self._last_places[_name(key)] = places
        k = self.size
        pieces = []
        for img, (r, c) in zip(flat, places):  # differentiable w.r.t. the patch (and the image outside it)
            top, mid, bottom = img[:, :r], img[:, r : r + k], img[:, r + k :]
            row = torch.cat([mid[:, :, :c], patch, mid[:, :, c + k :]], dim=-1)
            pieces.append(torch.cat([top, row, bottom], dim=-2))
        return torch.stack(pieces).reshape(image.shape)

    @property
    def perturb_draws(self) -> bool:
        """Offline, a patch at ``place="random"`` is pasted at a place drawn per sample at every call."""
        return self.place == "random"

    def delta_gradient(self, key: NestedKey, grad: torch.Tensor) -> torch.Tensor:
        """The gradient w.r.t. the patch from that w.r.t. the images of the last :meth:`perturb` of ``key``
        (summed over the samples, each at its own place): what Algorithm 1 accumulates."""
        k = self.size
        flat = grad.reshape(-1, *grad.shape[-3:])
        places = self._last_places[_name(key)]
        return sum(g[:, r : r + k, c : c + k] for g, (r, c) in zip(flat, places))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        self.in_env = True
        return super()._call(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        self.in_env = True
        self._discover(list(tensordict_reset.keys(True, True)))
        seed = tensordict_reset.get(self.seed_key, None)
        generator = (
            torch.Generator().manual_seed(int(seed.reshape(-1)[0]) + 104_729)
            if seed is not None
            else self._generator
        )
        for key in self.in_keys:
            shape = tuple(to_float_chw(tensordict_reset.get(key)).shape[-3:])
            self._ensure(key, shape)
            if self.place == "random":
                self._episode_places[_name(key)] = self._draw_place(shape, generator)
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        self.in_env = True
        return super().transform_observation_spec(observation_spec)

    # ------------------------------------------------------------------ sharing, persistence
    def clone(self) -> PatchUAP:
        other = super().clone()
        other.size, other.place, other.seed_key = self.size, self.place, self.seed_key
        other._images, other._generator, other.in_env = dict(self._images), self._generator, False
        other._episode_places, other._last_places = {}, {}
        return other

    def save(self, path: str | os.PathLike, **metadata) -> Path:
        return super().save(
            path,
            patch={
                "size": self.size,
                "place": self.place,
                "images": {n: list(s) for n, s in self._images.items()},
            },
            **metadata,
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> PatchUAP:
        """Rebuild a patch written by :meth:`save`."""
        plain = UAPTransform._read(path)
        if "patch" not in plain.metadata:
            raise ConfigError(f"{path} holds a perturbation, not a patch: load it with UAPTransform.load.")
        return cls.from_plain(plain)

    @classmethod
    def from_plain(cls, plain: UAPTransform) -> PatchUAP:
        """The patch that :meth:`save` wrote, from the file's plain reading (its ``patch`` metadata)."""
        info = plain.metadata.pop("patch")
        place = info["place"] if info["place"] == "random" else tuple(info["place"])
        patch = cls(list(plain.in_keys), size=int(info["size"]), place=place)
        for name, shape in info["images"].items():
            patch._ensure(_key(name), tuple(shape))
            with torch.no_grad():
                patch.params[name].copy_(plain.params[name])
        patch.metadata = plain.metadata
        return patch
