description: "task-adaptation study: SAC from proprioceptive states on walker_walk initialised from a walker_stand run (encoder, actor, critic), paper budget"
base: transfer/walker_walk-state-sac
init_from: runs/transfer-walker_stand-state-sac/seed{seed}
init_parts: encoder,actor,critic
