description: "DQN with ResNet-18 on ViZDoom medikit (health_gathering_supreme, AIC study Sec. 4.3, Table 1 baseline): 84x84 RGB, 3 stacked frames, frame skip 4, event reward (+100 medikit, -100 vial, -100 death, +1 per step), 1M frames (250k agent steps)"
env: {name: vizdoom, size: 84, frame_stack: 3, action_repeat: 4, reward: events}
encoder: {name: resnet, depth: 18, pool: before_last, feature_dim: 1024}  # AIC Sec. 4: flattened before the last pooling, 1024-d Linear + LayerNorm
agent: {name: dqn, batch_size: 32, lr: 1e-4, hidden_dim: 512, target_update_every: 1000, eps_init: 1.0, eps_final: 0.05, eps_steps: 25000, eval_eps: 0.05, double_q: true}
replay: {capacity: 100000, n_step: 3, gamma: 0.99}
precision: auto
channels_last: true
frames: 1000000
seed_frames: 20000
eval_every_frames: 50000
eval_episodes: 10
checkpoint_every_frames: 50000
device: cpu
