"""Craft a universal adversarial perturbation against a trained policy and measure it closed-loop.

    python train_uap.py                                   # embedded default: committed Lift BC, eps 16/255
    python train_uap.py task=lift policy=bc attack.eps=0.0314 attack.source=closed_loop attack.labels=policy

Algorithm 1 of the paper on the policy's own LossModule, the perturbation selected on validation
seeds, then clean vs uniform-noise vs UAP success on test seeds (configs/train_uap.yaml). The same command
as ``torchrl-uap-train-uap`` (:mod:`torchrl_uap.experiments.train_uap`).
"""

import torchrl_uap  # noqa: F401  (import order before any render)
from torchrl_uap.experiments.train_uap import main

if __name__ == "__main__":
    main()
