description: CPU-scale state-SAC expert on cartpole_swingup (200k env frames = 25k agent steps at action repeat 8), then 50 recorded episodes of 84x84 RGB + states
base: imitation/cartpole_swingup-expert
frames: 200000
eval_every_frames: 20000
checkpoint_every_frames: 50000
run_name: imitation-cartpole_swingup-expert-quick
