description: "task-adaptation study: pixel SVEA on walker_walk initialised from a walker_stand run (encoder, actor, critic), paper budget"
base: transfer/walker_walk-svea
init_from: runs/transfer-walker_stand-svea/seed{seed}
init_parts: encoder,actor,critic
