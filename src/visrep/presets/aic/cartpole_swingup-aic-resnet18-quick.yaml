description: "CPU-scale AIC on cartpole_swingup with ResNet-18 at quarter width (16 stem channels, before the last pooling, 256-d head), 50k frames"
base: aic/cartpole_swingup-aic-quick
encoder: {name: resnet, depth: 18, width: 16, pool: before_last, feature_dim: 256}
agent: {batch_size: 32}
