description: DrQ (Kostrikov et al. 2020) on walker_walk with every setting of the authors' code (github denisyarats/drq config.yaml + drq.py), issue 12 audit - encoder target at critic_tau 0.01 (DrQ's target critic holds the encoder), temperature Adam betas (0.9, 0.999) lr 1e-3, batch 512, K=M=2, action repeat 2
env: {name: dmc, task: walker_walk, from_pixels: true, size: 84, frame_stack: 3, action_repeat: 2, render: standard}
encoder: {name: conv, depth: 4, channels: 32, feature_dim: 50, layer_norm: true, tanh: true}
agent: {name: sac, batch_size: 512, hidden_dim: 1024, hidden_depth: 2, critic_lr: 1e-3, actor_lr: 1e-3, alpha_lr: 1e-3, alpha_beta1: 0.9, init_temperature: 0.1, critic_tau: 0.01, encoder_tau: 0.01, critic_target_update_every: 2, actor_update_every: 2, log_std_min: -10.0, log_std_max: 2.0, actor_head: own, augment: shift, augment_pad: 4, k_target: 2, m_q: 2, diagnostics: true}
replay: {capacity: 100000, n_step: 1, gamma: 0.99}
frames: 500000
seed_frames: 2000  # DrQ num_seed_steps 1000 agent steps x action repeat 2
update_every_steps: 1
updates_per_step: 1
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 10000
device: auto
