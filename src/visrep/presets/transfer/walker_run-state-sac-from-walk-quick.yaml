description: "SAC from proprioceptive states on walker_run initialised from the quick walker_walk run, quick CPU scale"
base: transfer/walker_run-state-sac-quick
init_from: runs/transfer-walker_walk-state-sac-quick/seed{seed}
init_parts: encoder,actor,critic
