description: pixel SAC on ball_in_cup_catch with the task-adaptation study's appendix table (4-layer conv encoder as in SAC-AE, batch 128), 500k frames
env: {name: dmc, task: ball_in_cup_catch, from_pixels: true, size: 84, frame_stack: 3, action_repeat: 4}
encoder: {name: conv, depth: 4, channels: 32, feature_dim: 50, tanh: true}
agent: {name: sac, batch_size: 128}
replay: {capacity: 100000}
frames: 500000
seed_frames: 4000
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 100000
device: auto
