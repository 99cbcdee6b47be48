# python train_policy.py task=lift policy=bc seed=0
defaults:
  - policy: bc
  - _self_

task: lift
image_size: 84
data: null                 # default: data/demos/<task>_<image_size>px.hdf5 (collect_demos writes it)
seed: 0                    # training seed (weights init, batches)
run_dir: runs/policies/${task}_${policy.name}_${policy.encoder}_seed${seed}
epochs: 60
steps: null                # a budget in gradient steps instead of epochs (the same meaning on every task: an epoch
                           #   of Lift's short demos has ~3.4x fewer steps than one of Can's); the last epoch may be partial
batch_size: 64
lr: 3.0e-4
lr_schedule: null          # constant; or diffusers' schedules over the budget, e.g. {name: cosine, warmup_steps: 500}
                           #   (diffusion_policy's: linear warm-up, then cosine to 0 at the last step); a resumed run
                           #   goes on at the step it stopped at
weight_decay: 1.0e-6
adversarial: null          # a training-time defence: {kind: uap, eps: 0.0627} universal adversarial training (one
                           #   ascent step of a shared δ per batch, then the policy's step on the perturbed batch;
                           #   alpha: null = eps/8), or {kind: noise, eps: 0.0627} (its control: uniform noise)
precision: null            # the training step's math: null = float32 (the reference implementations'); bf16 = bfloat16
                           #   autocast around the loss's forward (weights, optimiser, EMA and every validation or
                           #   evaluation stay float32): 1.3-2.3x faster steps on a CPU with AVX512-BF16
                           #   (benchmarks/bench_train.py --precision bf16)
num_threads: 2
device: auto               # networks and batches: cpu, cuda[:K] or auto (a GPU if torch sees one); sim stays on CPU
eval:
  every: 10                # epochs between closed-loop validation
  every_steps: null        # or: gradient steps between validations (at the end of the epoch that crosses each multiple)
  episodes: 10             # validation seeds (never the test seeds)
  horizon: 200
progress: true

hydra:
  sweep:                   # python train_uap.py -m attack.eps=0.0157,0.0314 (one out_dir per cell)
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  run:
    dir: ${run_dir}/hydra
  job:
    chdir: false
  output_subdir: null
