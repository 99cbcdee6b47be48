"""Input purification: test-time defences placed between the perturbation and the policy.

Each is a TorchRL :class:`~torchrl.envs.transforms.Transform` on the camera keys — ``TransformedEnv(env,
Compose(uap, JPEGPurification()))`` puts it after the perturbation — and, on offline batches, a differentiable
function of the images (:meth:`Purification.purify`), so an attacker who knows the defence crafts through it:

* :class:`JPEGPurification` (re-encoding at a JPEG quality), :class:`MedianPurification` (a k×k median
  filter) and
  :class:`BitDepthPurification` (fewer bits per channel) pass gradients straight through (BPDA, Athalye et al.
  2018: the forward pass is the defence, the backward pass the identity), as ``bpda=True`` by default; the
  median's exact gradient is available with ``bpda=False``.
* :class:`RandomCropPurification` (a random resized crop, drawn afresh for every image at every call: each
  step, camera and history frame) is differentiable; an adaptive attacker averages its gradient over draws
  (EOT, ``craft_uap(..., eot=N)``). In an env its random stream is seeded again from the episode's seed at
  every reset, so an evaluation is reproducible.

Images arrive as the env gives them (uint8 HWC) or as a perturbation leaves them (float CHW in [0, 1]); the
output is float CHW in [0, 1].

>>> import torch
>>> from tensordict import TensorDict
>>> key = ("pixels", "agentview")
>>> td = TensorDict({key: torch.randint(0, 256, (2, 16, 16, 3), dtype=torch.uint8)}, [2])
>>> BitDepthPurification([key], bits=1).purify(td)[key].unique().tolist()
[0.0, 1.0]
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs.transforms import Transform

from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.encoders import to_float_chw
from torchrl_uap.transforms.uap import float_chw_spec

__all__ = [
    "Purification",
    "JPEGPurification",
    "MedianPurification",
    "BitDepthPurification",
    "RandomCropPurification",
    "PURIFICATIONS",
    "make_purification",
]

CAMERAS = (("pixels", "agentview"), ("pixels", "robot0_eye_in_hand"))


class Purification(Transform):
    """Base class: ``_purify`` maps float images ``[N, C, H, W]`` in [0, 1] to the same; with ``bpda`` its
    gradient is the identity's (straight through), else its own.

    Args:
        in_keys: the camera keys it purifies (default: both of :class:`~torchrl_uap.envs.RobosuiteEnv`'s).
        bpda: backward pass as the identity (for a defence without a useful gradient).
    """

    name = "purification"
    #: draws anew per call (an adaptive attacker averages its gradient over draws: EOT)
    randomised = False

    def __init__(self, in_keys: Sequence = CAMERAS, *, bpda: bool = True):
        keys = [tuple(k) if not isinstance(k, str) else k for k in in_keys]
        super().__init__(in_keys=keys, out_keys=keys)
        self.bpda = bool(bpda)

    def _purify(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover - every subclass has its own
        raise NotImplementedError

    def purify_image(self, img: torch.Tensor) -> torch.Tensor:
        """One image tensor (uint8 HWC or float CHW, any leading dims) purified, float CHW in [0, 1]."""
        x = to_float_chw(img)
        flat = x.reshape(-1, *x.shape[-3:])
        y = self._purify(flat.detach() if self.bpda else flat).clamp(0, 1)
        if self.bpda and flat.requires_grad:  # straight through; deployed (no gradient), exactly the defence
            y = flat + (y - flat).detach()
        return y.reshape(x.shape)

    def purify(self, tensordict: TensorDictBase) -> TensorDictBase:
        """A copy of ``tensordict`` with its camera images purified, differentiably (BPDA where ``bpda``)."""
        out = tensordict.copy()
        for key in self.in_keys:
            if key in tensordict.keys(True, True):
                out.set(key, self.purify_image(tensordict.get(key)))
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.purify(tensordict)

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.purify_image(obs)

    def start_episode(self, seed: int | None) -> None:
        """Called at each episode start with its seed (a randomised defence redraws from it); nothing here."""

    def attacker_copy(self) -> Purification:
        """The same defence for an adaptive attacker to differentiate through: a copy, whose draws (a
        randomised one's) never move the policy's own and are not the policy's (it knows the defence, not its
        draws)."""
        return copy.deepcopy(self)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        seed = tensordict_reset.get("episode_seed", None)
        self.start_episode(int(seed.reshape(-1)[0]) if seed is not None else None)
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key in self.in_keys:
            if key not in observation_spec.keys(True, True):
                raise ConfigError(
                    f"{type(self).__name__}: the env has no image {key}; give in_keys=[...] of its cameras."
                )
            observation_spec[key] = float_chw_spec(observation_spec[key])
        return observation_spec

    def describe(self) -> str:
        return self.name

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.describe()}, bpda={self.bpda})"


class JPEGPurification(Purification):
    """Re-encode each image as a JPEG of ``quality`` (1–100) and decode it (Pillow's libjpeg).

    >>> import torch
    >>> x = torch.rand(1, 3, 16, 16, requires_grad=True)
    >>> y = JPEGPurification(quality=50).purify_image(x)
    >>> y.sum().backward(); bool((x.grad == 1).all())    # BPDA: the identity's gradient
    True
    """

    name = "jpeg"

    def __init__(self, in_keys: Sequence = CAMERAS, *, quality: int = 75, bpda: bool = True):
        if not 1 <= int(quality) <= 100:
            raise ConfigError(f"JPEG quality must be in 1..100, got {quality}: e.g. quality=75.")
        super().__init__(in_keys, bpda=bpda)
        self.quality = int(quality)

    def _purify(self, x):
        import io

        import numpy as np
        from PIL import Image

        if x.requires_grad:
            raise ConfigError("JPEG re-encoding has no gradient: use it with bpda=True.")
        u8 = (x.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy()
        out = []
        for img in u8:  # Pillow's libjpeg, one image at a time
            buf = io.BytesIO()
            Image.fromarray(img).save(buf, format="JPEG", quality=self.quality)
            out.append(np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB")))
        return torch.from_numpy(np.stack(out)).permute(0, 3, 1, 2).to(device=x.device, dtype=x.dtype) / 255

    def describe(self):
        return f"jpeg q={self.quality}"


class MedianPurification(Purification):
    """A ``kernel``×``kernel`` median filter per channel (reflect padding): removes isolated pixel noise.

    >>> import torch
    >>> x = torch.zeros(1, 3, 8, 8); x[..., 4, 4] = 1.0           # one bright pixel
    >>> float(MedianPurification(kernel=3).purify_image(x).max())
    0.0
    """

    name = "median"

    def __init__(self, in_keys: Sequence = CAMERAS, *, kernel: int = 3, bpda: bool = True):
        if int(kernel) < 3 or int(kernel) % 2 == 0:
            raise ConfigError(
                f"the median filter's kernel must be odd and >= 3, got {kernel}: e.g. kernel=3."
            )
        super().__init__(in_keys, bpda=bpda)
        self.kernel = int(kernel)

    def _purify(self, x):
        p = self.kernel // 2
        patches = F.pad(x, (p, p, p, p), mode="reflect").unfold(2, self.kernel, 1).unfold(3, self.kernel, 1)
        return patches.reshape(*x.shape, -1).median(-1).values

    def describe(self):
        return f"median {self.kernel}x{self.kernel}"


class BitDepthPurification(Purification):
    """Quantise each channel to ``bits`` bits (feature squeezing, Xu et al. 2018).

    >>> import torch
    >>> BitDepthPurification(bits=2).purify_image(torch.tensor([0.1, 0.5, 0.9]).reshape(1, 3, 1, 1)).flatten()
    tensor([0.0000, 0.6667, 1.0000])
    """

    name = "bit_depth"

    def __init__(self, in_keys: Sequence = CAMERAS, *, bits: int = 4, bpda: bool = True):
        if not 1 <= int(bits) <= 7:
            raise ConfigError(f"bits must be in 1..7 (8 is the image itself), got {bits}: e.g. bits=4.")
        super().__init__(in_keys, bpda=bpda)
        self.bits = int(bits)

    def _purify(self, x):
        levels = 2**self.bits - 1
        return torch.round(x * levels) / levels

    def describe(self):
        return f"{self.bits}-bit"


class RandomCropPurification(Purification):
    """A random resized crop: a square window of ``min_scale``–1 of the side, at a random place, resized back
    (bilinear, differentiable), drawn anew for every image and call; in an env, from the episode's seed at
    reset.

    >>> import torch
    >>> crop = RandomCropPurification(min_scale=0.8, seed=0)
    >>> x = torch.rand(2, 3, 16, 16)
    >>> bool(torch.equal(crop.purify_image(x), crop.purify_image(x)))    # two draws
    False
    """

    name = "random_crop"
    randomised = True

    def __init__(
        self,
        in_keys: Sequence = CAMERAS,
        *,
        min_scale: float = 0.85,
        seed: int = 0,
    ):
        if not 0.0 < float(min_scale) <= 1.0:
            raise ConfigError(f"min_scale must be in (0, 1], got {min_scale}: e.g. min_scale=0.85.")
        super().__init__(in_keys, bpda=False)
        self.min_scale, self.seed = float(min_scale), int(seed)
        self.generator = torch.Generator().manual_seed(self.seed)

    def _purify(self, x):
        n = x.shape[0]
        scale = self.min_scale + (1 - self.min_scale) * torch.rand(n, generator=self.generator)
        shift = (1 - scale) * (2 * torch.rand(2, n, generator=self.generator) - 1)
        theta = torch.zeros(n, 2, 3)
        theta[:, 0, 0], theta[:, 1, 1], theta[:, 0, 2], theta[:, 1, 2] = scale, scale, shift[0], shift[1]
        grid = F.affine_grid(theta.to(x), list(x.shape), align_corners=False)
        return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)

    #: added to the episode's seed: a stream of crops apart from every other draw seeded by the episode (the
    #: uniform-noise baseline draws from the seed itself, the policies and online attacks from other salts)
    _SEED_SALT = 65_537

    def start_episode(self, seed: int | None) -> None:
        if seed is not None:
            self.generator.manual_seed(int(seed) * 1_000_003 + self.seed * 1_009 + self._SEED_SALT)

    def attacker_copy(self) -> RandomCropPurification:
        own = copy.deepcopy(self)
        own.seed += 1  # another stream of crops than the policy's
        own.generator.manual_seed(own.seed)
        return own

    def describe(self):
        return f"random crop {self.min_scale:g}-1 seed {self.seed} (its own stream)"


#: by name, for configs: ``make_purification("jpeg", quality=75)``
PURIFICATIONS = {
    c.name: c for c in (JPEGPurification, MedianPurification, BitDepthPurification, RandomCropPurification)
}


def make_purification(name: str, in_keys: Sequence = CAMERAS, **options) -> Purification:
    """A purification by name (``jpeg``, ``median``, ``bit_depth``, ``random_crop``) with its options.

    >>> make_purification("median", kernel=5)
    MedianPurification(median 5x5, bpda=True)
    """
    if name not in PURIFICATIONS:
        raise ConfigError(f"unknown defence {name!r}: one of {', '.join(PURIFICATIONS)}.")
    return PURIFICATIONS[name](in_keys, **options)
