description: "task-adaptation study: pixel SAC+AE on humanoid_run initialised from a humanoid_stand run (encoder, actor, critic, decoder), paper budget"
base: transfer/humanoid_run-sacae
init_from: runs/transfer-humanoid_stand-sacae/seed{seed}
init_parts: encoder,actor,critic,objective
