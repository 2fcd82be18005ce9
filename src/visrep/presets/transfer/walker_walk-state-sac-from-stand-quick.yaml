description: "SAC from proprioceptive states on walker_walk initialised from the quick walker_stand run, quick CPU scale"
base: transfer/walker_walk-state-sac-quick
init_from: runs/transfer-walker_stand-state-sac-quick/seed{seed}
init_parts: encoder,actor,critic
