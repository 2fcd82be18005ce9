description: >
  Decoupled PPO on a frozen infomax-action-pretrained 6-conv encoder (the study's infomax-action agent): only the actor and
  critic heads learn and the rollout stores 64-d features. Encoder: the newest carracing/pretrain-infomax-action run
  unless encoder.checkpoint=PATH.
base: carracing/ppo-raw
encoder:
  name: conv6
  checkpoint: runs/carracing-pretrain-infomax-action/latest
  freeze: true
