description: "AIC on DQN with greedy bootstrapping on the discrete fake env (Discrete(5), 16x16 pixels), tiny conv encoder and heads; for tests and smoke runs, seconds"
paradigm: alternating
env: {name: fake, from_pixels: true, size: 16, frame_stack: 2, episode_steps: 20, discrete: true, action_dim: 2}
encoder: {name: conv, depth: 2, channels: 8, feature_dim: 16}
agent: {name: aic_dqn, batch_size: 16, hidden_dim: 32, dynamics_hidden_dim: 32, lr: 1e-3, adaptor_lr: 1e-3, target_update_every: 10, eps_steps: 200, eval_eps: 0.0, double_q: true}
replay: {capacity: 2000, n_step: 3, gamma: 0.99}
alternate: {mode: greedy, collect_frames: 60, min_epochs: 1, max_epochs: 2, tolerance: 0.01, convergence_key: representation/loss, policy_updates: 20}
frames: 200
seed_frames: 80
eval_every_frames: 100
eval_episodes: 2
checkpoint_every_frames: 100
log_every_frames: 50
tensorboard: false
device: cpu
torch_threads: 1
