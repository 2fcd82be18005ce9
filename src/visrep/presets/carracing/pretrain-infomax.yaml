description: >
  Spatio-temporal InfoMax (ST-DIM global-local + local-local InfoNCE between consecutive agent steps) on
  the 6-conv encoder: Adam 1e-3, batch 1024, 5000 epochs (study appendix); stacks spaced by the frame skip.
paradigm: on_policy
env:
  name: car_racing
encoder:
  name: conv6
objective:
  name: infomax
  action_weight: 0.0
  lr: 0.001
pretrain:
  dataset: runs/carracing-collect-random/latest/dataset.npz
  epochs: 5000
  batch_size: 1024
  lr: 0.001
  stack: 4
  spacing: 0  # 0: the dataset's frame skip, i.e. the RL frame skip it was collected at (study Sec. 3)
  offset: 0  # 0: one agent step of the dataset's frame skip
