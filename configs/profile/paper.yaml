# The paper's scale: ResNet-18 encoders (train them with `train_policy.py policy.encoder=resnet18`, 200 demos),
# robomimic/Diffusion Policy evaluation horizon (400 steps for the proficient-human tasks), 84 px.
# Square needs longer than the CPU profile's 200 steps; use with a GPU machine or a SLURM launcher.
name: paper
encoder: resnet18
image_size: 84
horizon: 400
device: cuda               # networks on the GPU (fails with a one-line error where torch sees none); sim on CPU
