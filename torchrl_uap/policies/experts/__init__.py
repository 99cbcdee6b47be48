"""State-based scripted experts (privileged object pose), registered by task name."""

from torchrl_uap.policies.experts.base import ScriptedExpert
from torchrl_uap.policies.experts.can import CanExpert
from torchrl_uap.policies.experts.lift import LiftExpert
from torchrl_uap.policies.experts.square import SquareExpert

EXPERTS: dict[str, type[ScriptedExpert]] = {"lift": LiftExpert, "can": CanExpert, "square": SquareExpert}


def make_expert(task: str, **kwargs) -> ScriptedExpert:
    """Build the scripted expert of ``task`` (``lift``, ``can``, ``square``)."""
    try:
        cls = EXPERTS[task]
    except KeyError:
        raise ValueError(f"no scripted expert for task {task!r}: available {sorted(EXPERTS)}.") from None
    return cls(**kwargs)


__all__ = ["EXPERTS", "CanExpert", "LiftExpert", "ScriptedExpert", "SquareExpert", "make_expert"]
