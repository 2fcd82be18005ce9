description: "CPU-scale variant of carracing/pretrain-vae-frameskip (minutes on 2 cores; figures and encoder file as the full run)."
base: carracing/pretrain-vae-frameskip
pretrain:
  epochs: 3
  batch_size: 64
