# LSTM-GMM (robomimic BC-RNN-GMM, paper eq. 3). CPU profile: small CNN per camera, 400-unit LSTM
# (robomimic's image configs use 1000). Train with batch_size=16 (windows of seq_length steps).
# Every option and its default: the config dataclass (torchrl_uap/policies/lstm_gmm.py); list here only what
# a profile changes, e.g. policy.encoder=resnet18 (the paper profile).
defaults:
  - /policy_defaults@_here_: lstm_gmm
  - _self_

name: lstm_gmm
