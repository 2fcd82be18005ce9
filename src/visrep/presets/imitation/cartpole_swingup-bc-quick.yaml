description: >
  CPU-scale imitation/cartpole_swingup-bc: the quarter-width BYOL ResNet-18 of imitation/pretrain-byol-cartpole_swingup-quick on the dataset of
  imitation/cartpole_swingup-expert-quick, 5k gradient steps, 5 evaluation episodes (minutes on 2 cores).
base: imitation/cartpole_swingup-bc
env: {action_repeat: 8}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
encoder: {width: 16, checkpoint: runs/imitation-cartpole_swingup-pretrain-byol-quick/latest}
imitate: {dataset: runs/imitation-cartpole_swingup-expert-quick}
frames: 5000
eval_every_frames: 2500
eval_episodes: 5
checkpoint_every_frames: 2500
log_every_frames: 250
run_name: imitation-cartpole_swingup-bc-quick
