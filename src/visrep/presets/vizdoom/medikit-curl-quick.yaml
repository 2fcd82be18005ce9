description: "CPU-scale variant (ResNet-18 at quarter width, 16 stem channels) of vizdoom/medikit-curl: 40k frames (10k agent steps), batch 16, epsilon decayed over 2.5k steps, 3 evaluation episodes"
base: vizdoom/medikit-curl
encoder: {width: 16, feature_dim: 256}  # CPU scale: the 256-d head of the recorded quick runs (the study: 1024)
agent: {batch_size: 16, eps_steps: 2500, target_update_every: 250}
replay: {capacity: 20000}
frames: 40000
seed_frames: 2000
eval_every_frames: 10000
eval_episodes: 3
checkpoint_every_frames: 10000
