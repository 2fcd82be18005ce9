description: "task-adaptation study: pixel SVEA on humanoid_run initialised from a humanoid_walk run (encoder, actor, critic), paper budget"
base: transfer/humanoid_run-svea
init_from: runs/transfer-humanoid_walk-svea/seed{seed}
init_parts: encoder,actor,critic
