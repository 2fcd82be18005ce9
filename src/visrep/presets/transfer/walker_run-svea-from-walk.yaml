description: "task-adaptation study: pixel SVEA on walker_run initialised from a walker_walk run (encoder, actor, critic), paper budget"
base: transfer/walker_run-svea
init_from: runs/transfer-walker_walk-svea/seed{seed}
init_parts: encoder,actor,critic
