description: >
  Decoupled PPO on a frozen vae-pretrained 6-conv encoder (the study's vae agent): only the actor and
  critic heads learn and the rollout stores 64-d features. Encoder: the newest carracing/pretrain-vae run
  unless encoder.checkpoint=PATH.
base: carracing/ppo-raw
encoder:
  name: conv6
  checkpoint: runs/carracing-pretrain-vae/latest
  freeze: true
  final_relu: false
