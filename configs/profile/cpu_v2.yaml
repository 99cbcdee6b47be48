# The CPU profile's second protocol (the earlier one is profile=cpu): the same small CNN encoders at 84 px, with
# - training budgets in gradient steps, the same on every task, chosen by the recipe search on validation seeds
#   (docs/results/recipes.md; a budget whose search has not finished is the search's own, marked below);
# - every task at the paper's 400-step horizon, in training validation and in every cell;
# - Table II cells of 20 episodes per (source seed, target seed) pair;
# - three training seeds on Lift and Can, two on Square (task_train_seeds);
# - attack strength checked: a UAP whose attack loss rose < 25% is crafted again with 3x the epochs, the one
#   with the lower validation success kept (both recorded);
# - checkpoints of its own under runs/policies/cpu_v2 (a checkpoint of the earlier protocol never stands in), a root
#   of its own (runs/study/cpu_v2) and an archive of its own.
# craft_minutes are the earlier protocol's (horizon 200, no UAP crafted again): until this protocol's first UAPs of an
# algorithm are in, deadlines go by them.
defaults:
  - cpu
  - _self_

name: cpu_v2
policies: runs/policies/cpu_v2
task_horizon: {lift: 400, can: 400, square: 400}
task_train_seeds: {square: [0, 1]}   # training seeds where not the paper's three (a CPU budget's rule: Square is
                           #   the costliest task); train_seeds=[...] on the command line still overrides
train:                     # train_policy overrides per algorithm; validation every 2 500 steps on 20 validation seeds
  bc: [steps=20000, batch_size=64, eval.every_steps=2500, eval.episodes=20]          # search: the run's budget
  lstm_gmm: [steps=20000, batch_size=16, eval.every_steps=2500, eval.episodes=20, policy.pad_windows=true,
             policy.rnn_hidden=1000, lr=1e-4, weight_decay=0]
                         #   Lift curve: 1.00 at every validation, 2.5k-20k; robomimic's padded windows (a
                         #   window from every step: 0.75 / 0.75 at 2.5k / 5k steps against 0.45 / 0.35 for
                         #   windows inside the demo),
                         #   then robomimic's LSTM of 1000 units and Adam 1e-4 (1.00 / 1.00 against 0.75 / 0.75)
  ibc: [steps=20000, batch_size=64, eval.every_steps=2500, eval.episodes=20]         # Lift curve: 0.60-0.95 from 5k, no trend
  dp: [steps=30000, batch_size=16, eval.every_steps=2500, eval.episodes=20]          # Lift curve: 0.95 from 20k, 1.00 at 30k
  vqbet: [steps=20000, batch_size=16, eval.every_steps=2500, eval.episodes=20]       # Lift curve: 1.00 from 7.5k on
task_train:                # a task's own additions to the recipes above: bfloat16 autocast (precision=bf16: the
                           #   loss's forward; weights, optimiser and every validation float32) where none of the
                           #   task's seeds of the algorithm was trained in float32 before: LSTM-GMM and VQ-BeT on
                           #   Can and Square. Lift seed 0 in bf16 beside its float32 run (recipes/precision.plan):
                           #   LSTM-GMM 0.90 / 1.00 at 2.5k / 5k steps (float32 1.00 / 1.00), VQ-BeT 0.65 / 0.95 /
                           #   0.95 / 0.95 at 2.5k-10k (float32 0.85 / 0.95 / 1.00 / 1.00), training losses within 1%;
                           #   steps 1.6-1.7x faster (benchmarks/bench_train.py --precision bf16)
  can: {lstm_gmm: [precision=bf16], vqbet: [precision=bf16]}
  square: {lstm_gmm: [precision=bf16], vqbet: [precision=bf16]}
train_minutes:             # wall minutes per run of these budgets, validation included (one core each, the other
                           #   busy); a gradient step costs the same on every task, so task_cost does not scale
                           #   them. The longest measured on a 2-core AMD EPYC (summary.json: seconds and
                           #   val_seconds): BC 206-208 on Lift, 231 on Can; LSTM-GMM 334; IBC 357; DP 255
                           #   (154 on an Intel Xeon); VQ-BeT 182-224
  bc: 235
  lstm_gmm: 335
  ibc: 360
  dp: 255
  vqbet: 225
episodes:                  # test episodes per cell where an experiment's own default is not the protocol's
  transfer: 20
strengthen: {min_rise: 0.25, factor: 3}
clean_targets:             # the least mean clean success over training seeds (test seeds) the protocol sets out to
                           #   reach; the report says met, missed (with missed_targets' reason) or not yet judged
  lift: {bc: 0.90, lstm_gmm: 0.90, dp: 0.90, vqbet: 0.90, ibc: 0.75}
  can: {bc: 0.70, lstm_gmm: 0.85, dp: 0.90, vqbet: 0.90}   # within 0.1 of the paper's Table I; IBC: as it comes
  square: {bc: 0.50, lstm_gmm: 0.50, dp: 0.50, vqbet: 0.50}
missed_targets: {}         # {task: {algorithm: why}}: the reason a target was missed after an honest try
verdict_changes: {}        # {task: {claim: why}} (claims a-e): the reason a claim's verdict changed from the
                           #   earlier protocol's (the report lists each change with its numbers)
earlier: docs/results/study/archive   # the first protocol's cells: the report sets its verdicts beside these
archive: docs/results/study_cpu_v2/archive   # this protocol's own (python -m torchrl_uap.study.archive profile=cpu_v2)
