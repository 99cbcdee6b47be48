"""Train a behaviour-cloning policy from robomimic-layout demos (Hydra config: configs/train_policy.yaml).

    python train_policy.py task=lift policy=bc seed=0
    python train_policy.py task=lift policy=bc steps=20000 eval.every_steps=2500   # rerun: resumes

The same command as ``torchrl-uap-train-policy`` (:mod:`torchrl_uap.experiments.train_policy`).
"""

import torchrl_uap  # noqa: F401  (import order before any render)
from torchrl_uap.experiments.train_policy import main

if __name__ == "__main__":
    main()
