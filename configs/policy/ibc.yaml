# Implicit BC (paper eq. 4): energy MLP + derivative-free optimiser. CPU profile: small CNN per
# camera, 256 InfoNCE negatives (Diffusion Policy's IBC: 1024), 1024 DFO samples, 3 iterations.
# Every option and its default: the config dataclass (torchrl_uap/policies/ibc.py); list here only what
# a profile changes, e.g. policy.encoder=resnet18 (the paper profile).
defaults:
  - /policy_defaults@_here_: ibc
  - _self_

name: ibc
