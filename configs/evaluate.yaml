# python -m torchrl_uap.experiments.evaluate task=lift policy=lstm_gmm train_seeds=[0,1,2]
# python -m torchrl_uap.experiments.evaluate task=lift policy=dp +policy_overrides.inference=ddpm out_dir=runs/eval/lift_dp_ddpm
# Clean closed-loop success of trained policies on the test seeds: one results cell per training seed,
# then mean ± sample std over training seeds (the protocol's success rate).
defaults:
  - policy: bc
  - _self_

task: lift
image_size: 84
train_seeds: [0, 1, 2]     # which train_policy runs (runs/policies/<task>_<policy>_<encoder>_seed<k>/best)
episodes: 50               # test seeds (1_000_000 + i; never used for training or selection)
split: test                # test, or validation: the validation seeds, for decisions about a recipe
checkpoint: null           # one training seed's checkpoint directory (with train_seeds=[<its seed>])
policies: runs/policies    # where checkpoints are looked up (runs/policies/cpu_v2: the second study protocol's;
                           #   the committed checkpoints stand in only for the default)
horizon: 200
policy_overrides: {}       # inference-time options of the loaded checkpoints, e.g. +policy_overrides.inference=ddpm
out_dir: runs/eval/${task}_${policy.name}_${policy.encoder}   # give overrides their own out_dir
num_threads: 2
device: auto               # the policy: cpu, cuda[:K] or auto
progress: true

hydra:
  run:
    dir: ${out_dir}/hydra
  job:
    chdir: false
  output_subdir: null
