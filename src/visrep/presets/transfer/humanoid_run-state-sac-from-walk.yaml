description: "task-adaptation study: SAC from proprioceptive states on humanoid_run initialised from a humanoid_walk run (encoder, actor, critic), paper budget"
base: transfer/humanoid_run-state-sac
init_from: runs/transfer-humanoid_walk-state-sac/seed{seed}
init_parts: encoder,actor,critic
