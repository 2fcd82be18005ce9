description: "SAC from proprioceptive states on humanoid_walk initialised from the quick humanoid_stand run, quick CPU scale"
base: transfer/humanoid_walk-state-sac-quick
init_from: runs/transfer-humanoid_stand-state-sac-quick/seed{seed}
init_parts: encoder,actor,critic
