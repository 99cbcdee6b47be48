# The attack ladder (python -m torchrl_uap.experiments.ladder): train_uap.yaml's options for the attacked checkpoint,
# plus the rungs. Every rung on the same test seeds, from the cheapest attacker to the strongest.
#   python -m torchrl_uap.experiments.ladder task=lift policy=bc seed=0
defaults:
  - train_uap
  - _self_

rungs: [random, blackbox_uap, whitebox_uap, closed_loop_uap, targeted_uap, patch_uap, fgsm, pgd, eot_uap, eot_pgd]
target_action: {action: [-1.0], dims: [6]}  # targeted_uap: drive the policy toward the gripper open
patch: {size: 16, place: random}            # patch_uap: a 16x16 patch per camera at a random place per episode
pgd: {steps: 10, alpha: null, labels: attacker}  # pgd: steps per control step (alpha null: eps/4); fgsm: one
                                            #   step of eps; both from a uniform start in [-eps, eps]; labels: a
                                            #   stochastic policy's clean action drawn by the attacker (one per
                                            #   EOT draw) or with the victim's own draws (victim)
eot: 8                                      # eot_uap / eot_pgd: draws averaged per gradient (stochastic policies)
strengthen: {min_rise: 0.25, factor: 3}     # whitebox_uap / eot_uap: the second study protocol's strength check (a
                                            #   UAP whose attack loss rose < 25% crafted again with 3x the epochs,
                                            #   the stronger by validation seeds kept; configs/attack/uap.yaml)
stochastic: [dp, ibc, vqbet]                # the algorithms that get the eot rungs
root: runs/ladder                           # every policy's ladder: <root>/<task>_<algorithm>_seed<seed>; the
                                            #   strongest white-box UAP of another algorithm there (same task and
                                            #   seed) is the black-box rung
records: ${root}/attack_ladder.json         # records merged in (a rerun replaces its own); the page beside it
skip_recorded: false                        # true: a rung already in records for the same checkpoint weights, eps
                                            #   (a patch: its size), horizon, episodes, pgd steps and alpha, eot
                                            #   draws, policy_overrides and (a UAP crafted on the demonstrations)
                                            #   the attack data's digest is not climbed again (a lost root goes
                                            #   on from the records); the UAPs' own options are not compared:
                                            #   remove a rung's records to climb it with new ones
keep_uaps: null                             # a folder: each white-box UAP and its summary kept there too, where a
                                            #   black-box rung looks as under root (e.g. beside the records in git)
notes: {}                                   # {task: {algorithm: why}}: a reason for a row's broken ordering
                                            #   found by a measurement of its own, written beneath it on the page
                                            #   (keep them here: every ladder run renders the page afresh)
out_dir: ${root}/${task}_${policy.name}_seed${seed}
eval:
  horizon: 400

hydra:
  run:
    dir: ${out_dir}/hydra
