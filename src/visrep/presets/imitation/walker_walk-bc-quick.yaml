description: >
  CPU-scale imitation/walker_walk-bc: the quarter-width BYOL ResNet-18 of imitation/pretrain-byol-walker_walk-quick on the dataset of
  imitation/walker_walk-expert-quick, 5k gradient steps, 5 evaluation episodes (minutes on 2 cores).
base: imitation/walker_walk-bc
env: {action_repeat: 2}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
encoder: {width: 16, checkpoint: runs/imitation-walker_walk-pretrain-byol-quick/latest}
imitate: {dataset: runs/imitation-walker_walk-expert-quick}
frames: 5000
eval_every_frames: 2500
eval_episodes: 5
checkpoint_every_frames: 2500
log_every_frames: 250
run_name: imitation-walker_walk-bc-quick
