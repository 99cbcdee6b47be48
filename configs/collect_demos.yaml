# python -m torchrl_uap.collect_demos task=lift n=200 [out=path.hdf5] [image_size=84]
task: lift
n: 200                  # successful demos to keep
out: null               # default: ${TORCHRL_UAP_DATA:-data}/demos/<task>_<image_size>px.hdf5
image_size: 84
cameras: [agentview, robot0_eye_in_hand]
render_mode: fast       # fast | faithful (see docs/results/rendering.md)
horizon: null           # default: 3x the expert's typical episode length
seed: 0                 # env and expert seed; demos are reproducible from it
max_attempts: null      # default: 2n + 10 episodes before giving up
resume: true            # continue a killed collection from its .partial file
progress: true
valid_fraction: 0.1     # writes mask/train and mask/valid demo-name lists
expert:
  randomize: true
  noise_std: 0.05

hydra:
  run:
    dir: outputs/collect_demos/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
  output_subdir: null
