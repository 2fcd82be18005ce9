description: "pixel SVEA on walker_run initialised from the quick walker_stand run, quick CPU scale"
base: transfer/walker_run-svea-quick
init_from: runs/transfer-walker_stand-svea-quick/seed{seed}
init_parts: encoder,actor,critic
