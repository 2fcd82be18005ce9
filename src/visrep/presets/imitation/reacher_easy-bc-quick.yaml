description: >
  CPU-scale imitation/reacher_easy-bc: the quarter-width BYOL ResNet-18 of imitation/pretrain-byol-reacher_easy-quick on the dataset of
  imitation/reacher_easy-expert-quick, 5k gradient steps, 5 evaluation episodes (minutes on 2 cores).
base: imitation/reacher_easy-bc
env: {action_repeat: 4}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
encoder: {width: 16, checkpoint: runs/imitation-reacher_easy-pretrain-byol-quick/latest}
imitate: {dataset: runs/imitation-reacher_easy-expert-quick}
frames: 5000
eval_every_frames: 2500
eval_episodes: 5
checkpoint_every_frames: 2500
log_every_frames: 250
run_name: imitation-reacher_easy-bc-quick
