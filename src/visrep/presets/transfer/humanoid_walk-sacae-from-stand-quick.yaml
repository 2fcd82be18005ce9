description: "pixel SAC+AE on humanoid_walk initialised from the quick humanoid_stand run, quick CPU scale"
base: transfer/humanoid_walk-sacae-quick
init_from: runs/transfer-humanoid_stand-sacae-quick/seed{seed}
init_parts: encoder,actor,critic,objective
