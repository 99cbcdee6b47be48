"""The robosuite tasks this project knows, by the short names used everywhere (configs, files, CLI)."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_uap.errors import ConfigError

__all__ = ["TaskSpec", "TASKS", "get_task", "DEFAULT_CAMERAS", "PROPRIO_KEYS"]

#: The two cameras of robomimic's image datasets (front view and wrist).
DEFAULT_CAMERAS: tuple[str, ...] = ("agentview", "robot0_eye_in_hand")
#: Proprioception exposed to policies, in this order, as one flat ``"state"`` vector (3 + 4 + 2).
PROPRIO_KEYS: tuple[str, ...] = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")


@dataclass(frozen=True)
class TaskSpec:
    """What distinguishes one task: robosuite's class name and its extra constructor arguments.

    ``object_keys`` are robosuite observables concatenated (in order) into the privileged
    ``"object"`` vector; its first 7 entries are always the manipulated object's position and
    xyzw quaternion, which the scripted experts rely on.
    """

    name: str
    env_name: str
    object_keys: tuple[str, ...]
    env_kwargs: tuple[tuple[str, object], ...] = ()
    #: typical scripted-expert episode length in control steps (for planning budgets)
    expert_steps: int = 100


#: Easiest first, the paper's order (the report's 'harder task' comparisons go by it).
TASKS: dict[str, TaskSpec] = {
    "lift": TaskSpec("lift", "Lift", ("cube_pos", "cube_quat", "gripper_to_cube_pos"), expert_steps=60),
    "can": TaskSpec(
        "can",
        "PickPlaceCan",
        ("Can_pos", "Can_quat", "Can_to_robot0_eef_pos", "Can_to_robot0_eef_quat"),
        expert_steps=150,
    ),
    "square": TaskSpec(
        "square",
        "NutAssemblySquare",
        ("SquareNut_pos", "SquareNut_quat", "SquareNut_to_robot0_eef_pos", "SquareNut_to_robot0_eef_quat"),
        expert_steps=230,
    ),
}


def get_task(name: str) -> TaskSpec:
    """Look a task up by its short name, with an error that lists the valid ones."""
    key = str(name).lower()
    if key not in TASKS:
        raise ConfigError(f"unknown task {name!r}: choose one of {sorted(TASKS)} (e.g. task=lift).")
    return TASKS[key]
