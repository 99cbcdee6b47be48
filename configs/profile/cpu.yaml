# What fits this 2-core CPU machine: small CNN encoders at 84 px, 200-step episodes (experts need ~57 / 150 / 230).
name: cpu
encoder: small_cnn
image_size: 84
horizon: 200
device: cpu                # networks on the CPU (auto/cuda: see profile/paper.yaml)
