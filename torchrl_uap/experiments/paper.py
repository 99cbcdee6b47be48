"""The paper's own numbers, to set beside the study's (Table I of the paper in ``shared/seeds``, the spec).

Its Table I: task success as mean (std) over 3 training seeds × 50 initial conditions, unattacked and under each
policy's own white-box UAP at ε = 16/255, with robomimic's proficient-human demonstrations. The study here trains on
scripted demonstrations with the CPU profile (small CNN, 84 px, its horizons), so the two tables share the protocol
and the question, not the setting: compare what collapses and what does not, not the digits.
"""

from __future__ import annotations

__all__ = ["PAPER_TABLE_I"]

#: ``{task: {algorithm: ((clean mean, std), (UAP mean, std))}}`` as the paper's Table I prints them
PAPER_TABLE_I: dict[str, dict[str, tuple[tuple[float, float], tuple[float, float]]]] = {
    "lift": {"bc": ((0.97, 0.02), (0.07, 0.08)), "lstm_gmm": ((0.95, 0.08), (0.00, 0.00)),
             "ibc": ((0.76, 0.10), (0.69, 0.10)), "dp": ((1.00, 0.00), (0.47, 0.34)),
             "vqbet": ((1.00, 0.00), (0.41, 0.35))},
    "can": {"bc": ((0.76, 0.18), (0.00, 0.00)), "lstm_gmm": ((0.90, 0.05), (0.05, 0.06)),
            "ibc": ((0.02, 0.02), (0.01, 0.02)), "dp": ((0.97, 0.03), (0.00, 0.00)),
            "vqbet": ((0.97, 0.02), (0.01, 0.02))},
    "square": {"bc": ((0.50, 0.07), (0.00, 0.00)), "lstm_gmm": ((0.51, 0.09), (0.00, 0.00)),
               "ibc": ((0.00, 0.00), (0.01, 0.01)), "dp": ((0.96, 0.00), (0.01, 0.02)),
               "vqbet": ((0.59, 0.11), (0.02, 0.02))},
}
