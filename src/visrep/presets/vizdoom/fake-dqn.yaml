description: "DQN on the discrete fake env (Discrete(5) moves toward a goal, 16x16 pixels), tiny conv encoder; for tests and smoke runs, well under a minute"
env: {name: fake, from_pixels: true, size: 16, frame_stack: 2, episode_steps: 20, discrete: true, action_dim: 2}
encoder: {name: conv, depth: 2, channels: 8, feature_dim: 16}
agent: {name: dqn, batch_size: 32, hidden_dim: 64, lr: 1e-3, target_update_every: 50, eps_steps: 500, eval_eps: 0.0}
replay: {capacity: 5000}
frames: 1500
seed_frames: 200
eval_every_frames: 500
eval_episodes: 2
checkpoint_every_frames: 500
log_every_frames: 250
tensorboard: false
device: cpu
torch_threads: 1
