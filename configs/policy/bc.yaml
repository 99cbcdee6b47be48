# Vanilla BC (paper eq. 2). CPU profile: small CNN per camera; encoder=resnet18 for the paper profile.
# Every option and its default: the config dataclass (torchrl_uap/policies/bc.py); list here only what
# a profile changes, e.g. policy.encoder=resnet18 (the paper profile).
defaults:
  - /policy_defaults@_here_: bc
  - _self_

name: bc
