# Vanilla BC (paper eq. 2). CPU profile: small CNN per camera; encoder=resnet18 for the paper profile.
name: bc
encoder: small_cnn
crop: 76
num_keypoints: 32
feature_dim: 64
hidden: [256, 256]
