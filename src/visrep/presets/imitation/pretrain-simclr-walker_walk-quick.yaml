description: >
  CPU-scale variant of imitation/pretrain-simclr-walker_walk: the same ResNet-18 topology at a quarter of the
  width (16 channels in the stem, 128-d pooled features, about 1/16 of the FLOPs), heads
  hidden_dim: 512, projection_dim: 128, batch 128, 5 epochs (minutes on 2 cores). Give pretrain.dataset=RUN_DIR of
  `visrep expert imitation/walker_walk-expert-quick`.
base: imitation/pretrain-simclr-walker_walk
encoder: {width: 16}
objective: {hidden_dim: 512, projection_dim: 128}
pretrain: {epochs: 5, batch_size: 128, checkpoint_every_epochs: 1}
run_name: imitation-walker_walk-pretrain-simclr-quick
