description: CPU-scale state-SAC expert on walker_walk (200k env frames = 100k agent steps at action repeat 2), then 50 recorded episodes of 84x84 RGB + states
base: imitation/walker_walk-expert
env: {action_repeat: 2}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
frames: 200000
eval_every_frames: 20000
checkpoint_every_frames: 50000
run_name: imitation-walker_walk-expert-quick
