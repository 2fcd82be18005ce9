description: "SAC from proprioceptive states on humanoid_run initialised from the quick humanoid_walk run, quick CPU scale"
base: transfer/humanoid_run-state-sac-quick
init_from: runs/transfer-humanoid_walk-state-sac-quick/seed{seed}
init_parts: encoder,actor,critic
