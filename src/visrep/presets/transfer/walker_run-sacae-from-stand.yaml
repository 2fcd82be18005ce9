description: "task-adaptation study: pixel SAC+AE on walker_run initialised from a walker_stand run (encoder, actor, critic, decoder), paper budget"
base: transfer/walker_run-sacae
init_from: runs/transfer-walker_stand-sacae/seed{seed}
init_parts: encoder,actor,critic,objective
