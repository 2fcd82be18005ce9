description: >
  Raw-Pixel PPO on CarRacing-v3 at the decoupling study's appendix hyper-parameters (grey 96x96, frame
  skip 8, stack 4, 6-conv encoder trained end to end, buffer 5000, lr 1e-3, batch 128, 10 epochs, clip
  0.1, value coefficient 2, entropy 1e-4, TD(0) advantage); 4M frames, eval every 40k frames on 10
  episodes without exploration noise (study Sec. 5.1).
paradigm: on_policy
frames: 4000000
seed_frames: 0
eval_every_frames: 40000
eval_episodes: 10
checkpoint_every_frames: 200000
env:
  name: car_racing
  continuous: true
  frame_skip: 8
  frame_stack: 4
encoder:
  name: conv6
agent:
  name: ppo
  rollout_steps: 5000
  epochs: 10
  batch_size: 128
  lr: 0.001
  gamma: 0.99
  gae_lambda: 0.0
  clip: 0.1
  value_coef: 2.0
  entropy_coef: 0.0001
  hidden_dim: 100
