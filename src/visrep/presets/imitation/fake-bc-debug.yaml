description: tests and smoke checks - BC-MLP on a frozen random conv encoder over a fake-env expert dataset (give imitate.dataset=), budget in gradient steps, seconds on CPU
paradigm: imitation
env: {name: fake, from_pixels: true, size: 16, frame_stack: 2, episode_steps: 20}
encoder: {name: conv, depth: 2, channels: 8, feature_dim: 16, freeze: true}
agent: {name: bc, hidden: [64, 64], batch_size: 64}
imitate: {dataset: ""}
frames: 200
eval_every_frames: 100
eval_episodes: 2
checkpoint_every_frames: 100
log_every_frames: 50
tensorboard: false
device: cpu
torch_threads: 1
