description: >
  Decoupled PPO on a frozen infomax-pretrained 6-conv encoder (the study's infomax agent): only the actor and
  critic heads learn and the rollout stores 64-d features. Encoder: the newest carracing/pretrain-infomax run
  unless encoder.checkpoint=PATH.
base: carracing/ppo-raw
encoder:
  name: conv6
  checkpoint: runs/carracing-pretrain-infomax/latest
  freeze: true
