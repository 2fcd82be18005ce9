description: "Pixel SAC with the encoder of aic/cartpole_swingup-aic-resnet18-quick (ResNet-18 at quarter width, before the last pooling, 256-d head, batch 32) on cartpole_swingup, CPU scale, 50k frames"
base: aic/cartpole_swingup-sac-quick
encoder: {name: resnet, depth: 18, width: 16, pool: before_last, feature_dim: 256}
agent: {batch_size: 32}
