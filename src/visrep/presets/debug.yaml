description: fake pixel env, tiny budget, deterministic on CPU, two evaluations, well under a minute
env: {name: fake, from_pixels: true, size: 16, frame_stack: 2, episode_steps: 50}
encoder: {name: conv, depth: 2, channels: 8, feature_dim: 16}
agent: {name: sac, batch_size: 32, hidden_dim: 64, augment: shift, augment_pad: 2}
replay: {capacity: 5000}
frames: 1500
seed_frames: 250
eval_every_frames: 500
eval_episodes: 2
checkpoint_every_frames: 500
log_every_frames: 250
tensorboard: false
device: cpu
torch_threads: 1  # tiny networks: one thread avoids sync overhead and oversubscription
