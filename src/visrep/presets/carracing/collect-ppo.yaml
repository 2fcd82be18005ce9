description: >
  Frame dataset sampled along a Raw-Pixel PPO training run (the study, Sec. 4 "Data Collection"): the 10
  episodes are spread over every checkpoint the run kept (train it with keep_checkpoints=10 and
  checkpoint_every_frames=400000 to mirror "1000 frames out of every 300 episodes"). Pass the run:
  visrep collect carracing/collect-ppo collect.policy=runs/carracing-ppo-raw/seed1/STAMP
base: carracing/collect-random
collect:
  source: policy
  policy: runs/carracing-ppo-raw/latest
  checkpoints: all
