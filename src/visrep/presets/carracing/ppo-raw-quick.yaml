description: >
  CPU-scale Raw-Pixel PPO on CarRacing (about 10 minutes on 2 cores): 64k frames, rollouts of 1000 agent
  steps, training episodes cut after 20 agent steps without progress (training only; evaluation is raw).
base: carracing/ppo-raw
frames: 64000
eval_every_frames: 16000
eval_episodes: 2
eval_sampled_episodes: 5  # the sampled (training) policy beside the mean: docs/methods/ppo.md
checkpoint_every_frames: 0
env:
  no_progress_steps: 20
agent:
  rollout_steps: 1000
