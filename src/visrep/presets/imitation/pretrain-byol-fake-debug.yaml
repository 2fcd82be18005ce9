description: >
  tests and smoke checks - byol pretraining of a 4-channel ResNet-18 on a fake-env expert dataset
  (give pretrain.dataset=), tiny heads, 2 epochs, seconds on CPU
encoder: {name: resnet, depth: 18, width: 4, feature_dim: 0}
objective: {name: byol, hidden_dim: 16, projection_dim: 8}
pretrain: {dataset: "", epochs: 2, batch_size: 8, lr: 0.001, checkpoint_every_epochs: 1, figures: false}
tensorboard: false
progress: false
device: cpu
torch_threads: 1
run_name: imitation-fake-pretrain-byol-debug
