description: >
  VAE pretraining of the 6-conv encoder (study appendix): 4 stacked consecutive frames (spacing 1), batch
  64, Adam 3e-4, beta 1 annealed over the first 10 epochs, 2000 epochs. The latent (z = posterior mean)
  has no final ReLU. Dataset: the newest carracing/collect-random run unless pretrain.dataset=PATH.
paradigm: on_policy
env:
  name: car_racing
encoder:
  name: conv6
  final_relu: false
objective:
  name: vae
  beta: 1.0
  beta_anneal_epochs: 10
  lr: 0.0003
pretrain:
  dataset: runs/carracing-collect-random/latest/dataset.npz
  epochs: 2000
  batch_size: 64
  lr: 0.0003
  stack: 4
  spacing: 1
