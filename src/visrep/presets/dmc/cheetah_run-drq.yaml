description: DrQ (Kostrikov et al. 2020) from pixels on cheetah_run, paper scale (500k frames, batch 512, K=M=2, action repeat 4)
env: {name: dmc, task: cheetah_run, from_pixels: true, size: 84, frame_stack: 3, action_repeat: 4}
encoder: {name: conv, depth: 4, channels: 32, feature_dim: 50, tanh: true}
agent: {name: sac, batch_size: 512, critic_lr: 2e-4, actor_lr: 2e-4, alpha_lr: 2e-4, init_temperature: 0.1, augment: shift, augment_pad: 4, k_target: 2, m_q: 2}
replay: {capacity: 100000}
frames: 500000
seed_frames: 4000
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 100000
device: auto
