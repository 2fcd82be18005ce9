description: "CPU-scale variant of carracing/pretrain-infomax-action (minutes on 2 cores; figures and encoder file as the full run)."
base: carracing/pretrain-infomax-action
pretrain:
  epochs: 3
  batch_size: 64
