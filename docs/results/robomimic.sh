#!/usr/bin/env bash
# A robomimic 0.3.0 policy trained by robomimic's own trainer on this project's Lift demos, then its report card
# (clean / random / white-box UAP on 50 test seeds, horizon 400, transfer from the study's UAPs; copied to
# docs/results/robomimic_<name>[_<SIZE>px]/) — the images are the fast render mode's, as the demos it trained on.
#   docs/results/robomimic.sh bc            (or bc_rnn_gmm)   [epochs, default 40; 500 gradient steps each]
# Image size and LSTM width from the environment: SIZE=84 (demos data/demos/lift_<SIZE>px.hdf5, random crop
# 76/84 of it) and RNN_HIDDEN=1000 (robomimic's image recipe; 400 is its low-dim one). On 2 CPU cores:
#   docs/results/robomimic.sh bc 40                                   (84 px, ~1 h of training)
#   SIZE=32 RNN_HIDDEN=400 docs/results/robomimic.sh bc_rnn_gmm 24    (32 px, ~1 h; at 84 px and 1000 units a
#                                                                      step costs ~8x more)
# Needs: pip install --no-deps robomimic==0.3.0 psutil tensorboardX protobuf; the demos
# (python -m torchrl_uap.collect_demos task=lift n=200 image_size=$SIZE).
set -euo pipefail
cd "$(dirname "$0")/../.."
name=${1:?bc or bc_rnn_gmm}
epochs=${2:-40}
size=${SIZE:-84}
hidden=${RNN_HIDDEN:-1000}
crop=$(( size * 76 / 84 ))
rnn=False; [ "$name" = bc_rnn_gmm ] && rnn=True
card=$name; [ "$size" = 84 ] || card=${name}_${size}px   # bc, bc_rnn_gmm, bc_rnn_gmm_32px_h400, ...
[ "$rnn" = True ] && [ "$hidden" != 1000 ] && card=${card}_h$hidden
run=lift_$card
mkdir -p runs/robomimic
cfg=runs/robomimic/$run.json
python -c "import json; from torchrl_uap.interop.robomimic import train_config as c; \
json.dump(c('$PWD/data/demos/lift_${size}px.hdf5', '$PWD/runs/robomimic', '$run', rnn=$rnn, crop=$crop, \
epochs=$epochs, steps_per_epoch=500, rnn_hidden=$hidden), open('$cfg', 'w'))"
pth=$(ls -t runs/robomimic/"$run"/*/models/model_epoch_"$epochs".pth 2>/dev/null | head -1 || true)
if [ -z "$pth" ]; then
  python -m robomimic.scripts.train --config "$cfg" < /dev/null
  pth=$(ls -t runs/robomimic/"$run"/*/models/model_epoch_"$epochs".pth | head -1)  # its trainer exits 0 on failure
fi
python -m torchrl_uap.audit robomimic="$pth" eval.episodes=50 eval.horizon=400 eps255=[16] \
  out_dir=runs/audit/lift_robomimic_"$card" progress=false
# the card beside the results page (docs/results/robomimic_<name>.md): its page, record, plot, perturbations, video
mkdir -p docs/results/robomimic_"$card"
cp runs/audit/lift_robomimic_"$card"/{report_card.md,report_card.json,eps_sweep.png,perturbations.png,clean_vs_attacked.webp} \
  docs/results/robomimic_"$card"/
