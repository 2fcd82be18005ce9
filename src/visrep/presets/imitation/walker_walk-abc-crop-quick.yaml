description: >
  CPU-scale imitation/walker_walk-abc-crop: the SAC-AE / DrQ conv encoder (4 layers, 32 channels, 50-d head) instead of a ResNet-18,
  BC-MLP hidden 256, 256, batch 128, 3k gradient steps on the dataset of imitation/walker_walk-expert-quick, 5 evaluation episodes.
base: imitation/walker_walk-abc-crop
env: {action_repeat: 2}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
encoder: {name: conv, depth: 4, channels: 32, feature_dim: 50, freeze: false}
agent: {hidden: [256, 256], batch_size: 128}
imitate: {dataset: runs/imitation-walker_walk-expert-quick}
frames: 3000
eval_every_frames: 1500
eval_episodes: 5
checkpoint_every_frames: 1500
log_every_frames: 250
run_name: imitation-walker_walk-abc-crop-quick
