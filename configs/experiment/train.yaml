# The checkpoints the other experiments evaluate: every algorithm x training seed, trained with the
# profile's recipe (profile.train.<algo>: train_policy overrides). Resumes unfinished runs, skips done ones.
name: train
