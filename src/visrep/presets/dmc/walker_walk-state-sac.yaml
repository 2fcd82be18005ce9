description: SAC from proprioceptive state on walker_walk (no action repeat), 500k steps
env: {name: dmc, task: walker_walk, from_pixels: false, frame_stack: 1, action_repeat: 1}
encoder: {name: identity}
agent: {name: sac, update_path: compiled, mlp_precision: auto, batch_size: 256, hidden_dim: 256, critic_lr: 3e-4, actor_lr: 3e-4, alpha_lr: 3e-4, alpha_beta1: 0.9, init_temperature: 1.0, critic_tau: 0.005, actor_update_every: 1, critic_target_update_every: 1}
replay: {capacity: 1000000}
frames: 500000
seed_frames: 5000
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 100000
device: auto
torch_threads: 1  # small MLPs: one thread beats two (less sync overhead)
flush_denormal: true  # Adam's tiny second moments turn denormal: ~4x slower steps without it
