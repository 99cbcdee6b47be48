# python -m torchrl_uap.experiments.expert_success task=lift n=50 first_seed=100000
task: lift
n: 50
first_seed: 100000      # seeds first_seed .. first_seed+n-1 (the experts were tuned on seeds < 100)
horizon: null           # default: 3x the expert's typical episode length
expert_seed: 0
out: null               # default: runs/expert_success/<task>/ (results TensorDict, memmap)

hydra:
  run:
    dir: outputs/expert_success/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
  output_subdir: null
