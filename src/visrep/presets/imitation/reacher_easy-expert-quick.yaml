description: CPU-scale state-SAC expert on reacher_easy (200k env frames = 50k agent steps at action repeat 4), then 50 recorded episodes of 84x84 RGB + states
base: imitation/reacher_easy-expert
env: {action_repeat: 4}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
frames: 200000
eval_every_frames: 20000
checkpoint_every_frames: 50000
run_name: imitation-reacher_easy-expert-quick
