description: >
  The tuned setting's pretraining frames (Sec. 5.2 / Sec. 3: 10,000 frames "extracted during the training of a
  single PPO agent from the RawPixel baseline"): episodes of carracing/ppo-raw-tuned's checkpoints at frame
  skip 6, so the pretraining stacks are spaced 6 apart. Pass the run: collect.policy=RUN_DIR.
base: carracing/collect-ppo
env: {frame_skip: 6}
collect:
  policy: runs/carracing-ppo-raw-tuned/latest
