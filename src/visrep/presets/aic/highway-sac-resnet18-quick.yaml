description: "CPU-scale aic/highway-sac-quick with ResNet-18 at quarter width (16 stem channels; 84x84 view), batch 32, 20k frames"
base: aic/highway-sac-quick
encoder: {name: resnet, depth: 18, width: 16, pool: before_last, feature_dim: 256}
agent: {batch_size: 32}
