"""Seed ranges: demonstrations, validation and test episodes never share an initial condition.

Validation seeds select checkpoints and perturbations; test seeds are only ever reported on.
The ranges are disjoint by construction (each holds a million seeds).
"""

from __future__ import annotations

__all__ = ["TEST_BASE", "VALIDATION_BASE", "test_seeds", "validation_seeds"]

TEST_BASE = 1_000_000
VALIDATION_BASE = 2_000_000
_SPAN = 1_000_000


def _seeds(base: int, n: int, offset: int) -> list[int]:
    if not (0 <= offset and offset + n <= _SPAN):  # past its span a split would run into the next one
        raise ValueError(f"at most {_SPAN} seeds per split, got offset {offset} + n {n}.")
    return [base + offset + i for i in range(int(n))]


def test_seeds(n: int, offset: int = 0) -> list[int]:
    """The ``n`` test seeds (results are reported on these only)."""
    return _seeds(TEST_BASE, n, offset)


def validation_seeds(n: int, offset: int = 0) -> list[int]:
    """The ``n`` validation seeds (model and perturbation selection)."""
    return _seeds(VALIDATION_BASE, n, offset)


test_seeds.__test__ = False  # not a pytest test function
