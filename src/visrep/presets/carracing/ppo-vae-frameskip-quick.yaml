description: "CPU-scale VAE-Frameskip PPO (the quick raw-pixel budget, frozen features)."
base: carracing/ppo-vae-frameskip
frames: 64000
eval_every_frames: 16000
eval_episodes: 2
eval_sampled_episodes: 5  # the sampled (training) policy beside the mean: docs/methods/ppo.md
checkpoint_every_frames: 0
env:
  no_progress_steps: 20
agent:
  rollout_steps: 1000
