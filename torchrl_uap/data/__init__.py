"""Data: robomimic-layout HDF5 demonstrations, written by our collections and read into replay buffers."""

from torchrl_uap.data.paths import default_demo_path
from torchrl_uap.data.robomimic import (
    RobomimicDataset,
    RobomimicWriter,
    camera_of,
    dataset_cache_dir,
    episode_to_robomimic,
    image_key,
    read_actions,
    read_demo,
)

__all__ = [
    "RobomimicDataset",
    "RobomimicWriter",
    "camera_of",
    "dataset_cache_dir",
    "default_demo_path",
    "episode_to_robomimic",
    "image_key",
    "read_actions",
    "read_demo",
]
