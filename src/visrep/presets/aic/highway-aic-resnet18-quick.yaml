description: "CPU-scale AIC on highway-env with ResNet-18 at quarter width (16 stem channels; 84x84 view), 20k frames"
base: aic/highway-aic-quick
encoder: {name: resnet, depth: 18, width: 16, pool: before_last, feature_dim: 256}
agent: {batch_size: 32}
