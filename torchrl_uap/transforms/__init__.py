"""TensorDict transforms: the universal perturbation (learnable), its random baseline, episode seeding."""

from torchrl_uap.transforms.seeding import EpisodeSeeds
from torchrl_uap.transforms.uap import DEFAULT_EPS, RandomPerturbation, UAPTransform

__all__ = ["DEFAULT_EPS", "EpisodeSeeds", "RandomPerturbation", "UAPTransform"]
