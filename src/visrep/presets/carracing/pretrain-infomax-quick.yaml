description: "CPU-scale variant of carracing/pretrain-infomax (minutes on 2 cores; figures and encoder file as the full run)."
base: carracing/pretrain-infomax
pretrain:
  epochs: 3
  batch_size: 64
