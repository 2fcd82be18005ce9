description: >
  Decoupled PPO on a frozen vae-frameskip-pretrained 6-conv encoder (the study's vae-frameskip agent): only the actor and
  critic heads learn and the rollout stores 64-d features. Encoder: the newest carracing/pretrain-vae-frameskip run
  unless encoder.checkpoint=PATH.
base: carracing/ppo-raw
encoder:
  name: conv6
  checkpoint: runs/carracing-pretrain-vae-frameskip/latest
  freeze: true
  final_relu: false
