description: >
  VICReg (Eq. 4-6, c0 = c1 = 25, c2 = 1, projector 8192 -> 8192, as VINN's VICReg.py) pretraining of a ResNet-18 (512-d pooled features, no head; from scratch, or
  encoder.weights=FILE for a local weights file) on the expert demonstrations of walker_walk, at the
  visual-imitation study's scale: 100 epochs, batch 512, Adam 1e-3 for encoder and heads, VINN's
  views (crop 0.6-1, colour jitter 0.3, grayscale 0.2, blur 0.2) on 84x84 frames, 3 stacked. Give
  pretrain.dataset=RUN_DIR of `visrep expert imitation/walker_walk-expert` (its demos/). docs/methods/ssl.md
encoder: {name: resnet, depth: 18, feature_dim: 0}
objective: {name: vicreg, lr: 0.001}
pretrain:
  dataset: ""
  epochs: 100
  batch_size: 512
  optimizer: adam
  lr: 0.001
  checkpoint_every_epochs: 10
  log_every: 10  # a train.csv row every 10 gradient steps: the study plots its Figs. 7-8 losses per step
run_name: imitation-walker_walk-pretrain-vicreg
precision: auto  # bf16 where this CPU / GPU runs it faster than fp32 (AMX, AVX512-BF16), else fp32 (visrep doctor; issue 30)
channels_last: true
