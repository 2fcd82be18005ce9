description: DrQ-v2 (Yarats et al. 2021) from pixels on reacher_easy, paper scale (1M frames, action repeat 2, n-step 3; replay 1M needs ~21 GB RAM, a GPU-machine preset)
env: {name: dmc, task: reacher_easy, from_pixels: true, size: 84, frame_stack: 3, action_repeat: 2}
encoder: {name: conv, depth: 4, channels: 32, feature_dim: 50, tanh: true}
agent: {name: drqv2, batch_size: 256, lr: 1e-4, std_init: 1.0, std_final: 0.1, std_duration: 500000, std_clip: 0.3}
replay: {capacity: 1000000, n_step: 3, gamma: 0.99}
frames: 1000000
seed_frames: 4000
update_every_steps: 2
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 100000
device: auto
