description: "CPU-scale AIC on highway-env: 84x84 view, small Conv-4 head and SAC heads, 20k frames (minutes to an hour on 2 cores)"
base: aic/highway-aic
env: {wide: false}
encoder: {feature_dim: 256}
agent: {batch_size: 64, hidden_dim: 256, dynamics_hidden_dim: 256}
replay: {capacity: 20000}
alternate: {collect_frames: 2000, max_epochs: 5, policy_updates: 1000, checkpoint_every_updates: 0}
frames: 20000
seed_frames: 2000
eval_every_frames: 2000
eval_episodes: 5
checkpoint_every_frames: 10000
device: cpu
