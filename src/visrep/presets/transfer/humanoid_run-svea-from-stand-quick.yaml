description: "pixel SVEA on humanoid_run initialised from the quick humanoid_stand run, quick CPU scale"
base: transfer/humanoid_run-svea-quick
init_from: runs/transfer-humanoid_stand-svea-quick/seed{seed}
init_parts: encoder,actor,critic
