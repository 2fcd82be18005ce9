description: "CPU-scale pixel SAC on highway-env with the encoder and heads of aic/highway-aic-quick (84x84 view, Conv-4, 256-d head, hidden 256, batch 64), 20k frames"
base: aic/highway-sac
env: {wide: false}
encoder: {feature_dim: 256}
agent: {batch_size: 64, hidden_dim: 256}
replay: {capacity: 20000}
frames: 20000
seed_frames: 2000
eval_every_frames: 2000
eval_episodes: 5
checkpoint_every_frames: 10000
device: cpu
