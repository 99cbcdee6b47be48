"""TensorDict transforms: episode seeding now; the UAP transform joins here."""

from torchrl_uap.transforms.seeding import EpisodeSeeds

__all__ = ["EpisodeSeeds"]
