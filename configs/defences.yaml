# Defences against an attacker who knows them (python -m torchrl_uap.experiments.defences): train_uap.yaml's options
# for the attacked checkpoint, plus the defences. For each: clean, random and white-box UAP success on the test seeds,
# the UAP crafted on the undefended policy (adaptive: false) and crafted through the defence (adaptive: true).
#   python -m torchrl_uap.experiments.defences task=lift policy=bc seed=0
#   python -m torchrl_uap.experiments.defences task=lift policy=bc trained.uat=runs/policies/lift_bc_uat/best
defaults:
  - train_uap
  - _self_

purifications:             # test-time, between the perturbation and the policy (torchrl_uap.transforms.purify)
  jpeg: {quality: 75}      #   BPDA (straight-through) gradients for the adaptive attacker
  median: {kernel: 3}
  bit_depth: {bits: 4}
  random_crop: {min_scale: 0.85}   # randomised: the adaptive attacker averages adaptive_eot draws per gradient
adaptive_eot: 8
stochastic: [dp, ibc, vqbet]  # the algorithms whose loss draws (as the attack ladder's): an attack of more EOT draws
                              #   is stronger by itself, so a randomised defence's gains are taken against as many
attack:
  strengthen: {min_rise: 0.25, factor: 3}  # every UAP here checked for strength as the attack ladder's white-box one
pgd: {steps: 10, alpha: null, labels: attacker}  # per-step PGD rows (the ladder's pgd), through the undefended
                           #   policy and through the defence; null: none
trained:                   # training-time: name -> checkpoint (its best/ directory) trained with train_policy.py
  uat: null                #   adversarial={kind:uap,...}, same task and algorithm (null: not measured)
  noise: null              #   adversarial={kind:noise,...}, its control; another name: +trained.<name>=<checkpoint>
records: runs/defences/defences.json  # records merged in as each cell is measured (a rerun replaces its own); the
                           #   page is written beside it
skip_recorded: false       # true: a cell already in records for the same checkpoint weights (and a trained defence's),
                           #   eps, horizon, episodes, defence settings and pgd options is not measured again (a lost
                           #   out_dir goes on from the records); the UAP's own options are not compared: remove a
                           #   cell's records to measure it anew
keep_uaps: null            # a folder: the undefended policy's UAP kept there too (<keep_uaps>/<out_dir name>/none/), so
                           #   that its remaining non-adaptive cells need not craft it again
ladder: null               # the attack ladder's records (e.g. docs/results/attack_ladder.json): the undefended row's
                           #   clean, random, white-box UAP and PGD cells it measured alike (same weights, eps,
                           #   horizon, episodes, overrides; PGD options and draws; the UAP's recipe) are taken from
                           #   there (from_ladder in their records), not measured twice
ladder_uaps: null          # the ladder's kept UAPs (its keep_uaps, e.g. docs/results/attack_ladder_uaps): the
                           #   white-box UAP is taken only with its file, which the non-adaptive cells attack with
out_dir: runs/defences/${task}_${policy.name}_seed${seed}
eval:
  horizon: 400

hydra:
  run:
    dir: ${out_dir}/hydra
