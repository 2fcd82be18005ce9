description: >
  BC-MLP (hidden 1000, 2048, ReLU, MSE, Adam 1e-3) on the frozen BYOL ResNet-18 of imitation/pretrain-byol-reacher_easy, trained on the
  50 expert episodes of imitation/reacher_easy-expert for the visual-imitation study's 120k gradient steps (frames = gradient steps here),
  evaluated every 10k steps over 10 episodes on the 84x84 pixel env, 3 stacked (study Table 1: BYOL+BC 67, ABC-crop 407, ABC-translate 180). For SimCLR / VICReg
  give encoder.checkpoint=runs/imitation-reacher_easy-pretrain-simclr/latest (or -vicreg), for an RL run's encoder its run dir
  (with that run's encoder options). docs/methods/imitation.md
paradigm: imitation
env: {name: dmc, task: reacher_easy, from_pixels: true, size: 84, frame_stack: 3, action_repeat: 1}
encoder: {name: resnet, depth: 18, feature_dim: 0, checkpoint: runs/imitation-reacher_easy-pretrain-byol/latest, freeze: true}
agent: {name: bc, hidden: [1000, 2048], lr: 0.001, batch_size: 256}
imitate: {dataset: runs/imitation-reacher_easy-expert}
frames: 120000
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 20000
log_every_frames: 1000
run_name: imitation-reacher_easy-bc
