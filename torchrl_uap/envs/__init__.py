"""Environments: robosuite tasks as TorchRL envs, with a fast software-rendering mode."""

from torchrl_uap.envs.fast_render import FastRenderXML, mesh_cache_dir
from torchrl_uap.envs.robosuite_env import RENDER_MODES, RobosuiteEnv, canonical_quat, continuous_quats
from torchrl_uap.envs.tasks import DEFAULT_CAMERAS, PROPRIO_KEYS, TASKS, TaskSpec, get_task

__all__ = [
    "DEFAULT_CAMERAS",
    "FastRenderXML",
    "PROPRIO_KEYS",
    "RENDER_MODES",
    "RobosuiteEnv",
    "TASKS",
    "TaskSpec",
    "canonical_quat",
    "continuous_quats",
    "get_task",
    "mesh_cache_dir",
]
