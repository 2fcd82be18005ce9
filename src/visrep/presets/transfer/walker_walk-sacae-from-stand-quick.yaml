description: "pixel SAC+AE on walker_walk initialised from the quick walker_stand run, quick CPU scale"
base: transfer/walker_walk-sacae-quick
init_from: runs/transfer-walker_stand-sacae-quick/seed{seed}
init_parts: encoder,actor,critic,objective
