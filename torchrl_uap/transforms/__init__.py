"""TensorDict transforms: the universal perturbation (learnable), its patch form, its random baseline, episode
seeding."""

from torchrl_uap.transforms.patch import PatchUAP
from torchrl_uap.transforms.seeding import EpisodeSeeds
from torchrl_uap.transforms.uap import DEFAULT_EPS, RandomPerturbation, UAPTransform

__all__ = ["DEFAULT_EPS", "EpisodeSeeds", "PatchUAP", "RandomPerturbation", "UAPTransform"]
