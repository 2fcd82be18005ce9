description: tests and smoke checks - a state SAC expert on the fake env (16x16 renders), tiny budget, 3 recorded episodes, seconds on CPU
env: {name: fake, from_pixels: false, size: 16, frame_stack: 1, episode_steps: 20}
encoder: {name: identity}
agent: {name: sac, batch_size: 32, hidden_dim: 32}
replay: {capacity: 2000}
frames: 300
seed_frames: 100
eval_every_frames: 300
eval_episodes: 1
checkpoint_every_frames: 0
log_every_frames: 100
tensorboard: false
progress: false
device: cpu
torch_threads: 1
run_name: imitation-fake-expert-debug
expert: {episodes: 3, size: 16}
