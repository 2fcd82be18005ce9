description: "task-adaptation study: SAC from proprioceptive states on walker_run initialised from a walker_walk run (encoder, actor, critic), paper budget"
base: transfer/walker_run-state-sac
init_from: runs/transfer-walker_walk-state-sac/seed{seed}
init_parts: encoder,actor,critic
