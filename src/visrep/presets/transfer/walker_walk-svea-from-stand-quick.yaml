description: "pixel SVEA on walker_walk initialised from the quick walker_stand run, quick CPU scale"
base: transfer/walker_walk-svea-quick
init_from: runs/transfer-walker_stand-svea-quick/seed{seed}
init_parts: encoder,actor,critic
