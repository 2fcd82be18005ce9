description: "pixel SAC+AE on humanoid_run initialised from the quick humanoid_walk run, quick CPU scale"
base: transfer/humanoid_run-sacae-quick
init_from: runs/transfer-humanoid_walk-sacae-quick/seed{seed}
init_parts: encoder,actor,critic,objective
