description: "task-adaptation study: pixel SVEA on humanoid_walk initialised from a humanoid_stand run (encoder, actor, critic), paper budget"
base: transfer/humanoid_walk-svea
init_from: runs/transfer-humanoid_stand-svea/seed{seed}
init_parts: encoder,actor,critic
