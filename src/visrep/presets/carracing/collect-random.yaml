description: >
  Frame dataset from a uniform random policy on CarRacing-v3 (grey 96x96, every env frame stored once,
  frame skip 8 and stack 4 recorded for the pretraining stacks). 10 episodes x 1,000 frames = the
  study's 10,000 frames. For data along a Raw-Pixel PPO run use carracing/collect-ppo.
paradigm: on_policy
env:
  name: car_racing
  frame_skip: 8
  frame_stack: 4
collect:
  source: random
  episodes: 10
  max_episode_frames: 1000
