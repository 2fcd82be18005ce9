description: CPU-scale state-SAC expert on cartpole_swingup (200k env frames = 25k agent steps at action repeat 8), then 50 recorded episodes of 84x84 RGB + states
base: imitation/cartpole_swingup-expert
env: {action_repeat: 8}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
frames: 200000
eval_every_frames: 20000
checkpoint_every_frames: 50000
run_name: imitation-cartpole_swingup-expert-quick
