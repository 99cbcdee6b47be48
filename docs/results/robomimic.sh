#!/usr/bin/env bash
# A robomimic 0.3.0 policy trained by robomimic's own trainer on this project's Lift demos, then its report card
# (clean / random / white-box UAP on 50 test seeds, horizon 400, transfer from the study's UAPs; copied to
# docs/results/robomimic_<name>/) — the images are the fast render mode's, as the demos it trained on.
#   docs/results/robomimic.sh bc            (or bc_rnn_gmm)   [epochs, default 40; 500 gradient steps each]
# Needs: pip install --no-deps robomimic==0.3.0 psutil tensorboardX protobuf; data/demos/lift_84px.hdf5.
set -euo pipefail
cd "$(dirname "$0")/../.."
name=${1:?bc or bc_rnn_gmm}
epochs=${2:-40}
rnn=False; [ "$name" = bc_rnn_gmm ] && rnn=True
mkdir -p runs/robomimic
cfg=runs/robomimic/lift_${name}.json
python -c "import json; from torchrl_uap.interop.robomimic import train_config as c; \
json.dump(c('$PWD/data/demos/lift_84px.hdf5', '$PWD/runs/robomimic', 'lift_$name', rnn=$rnn, crop=76, \
epochs=$epochs, steps_per_epoch=500), open('$cfg', 'w'))"
pth=$(ls -t runs/robomimic/lift_"$name"/*/models/model_epoch_"$epochs".pth 2>/dev/null | head -1 || true)
if [ -z "$pth" ]; then
  python -m robomimic.scripts.train --config "$cfg" < /dev/null
  pth=$(ls -t runs/robomimic/lift_"$name"/*/models/model_epoch_"$epochs".pth | head -1)  # its trainer exits 0 on failure
fi
python -m torchrl_uap.audit robomimic="$pth" eval.episodes=50 eval.horizon=400 eps255=[16] \
  out_dir=runs/audit/lift_robomimic_"$name" progress=false
# the card beside the results page (docs/results/robomimic_<name>.md): its page, record, plot, perturbations, video
mkdir -p docs/results/robomimic_"$name"
cp runs/audit/lift_robomimic_"$name"/{report_card.md,report_card.json,eps_sweep.png,perturbations.png,clean_vs_attacked.webp} \
  docs/results/robomimic_"$name"/
