description: "Initial decoupling as aic/cartpole_swingup-initial-quick with the quarter-width ResNet-18 of aic/cartpole_swingup-aic-resnet18-quick"
base: aic/cartpole_swingup-initial-quick
encoder: {name: resnet, depth: 18, width: 16, pool: before_last, feature_dim: 256}
agent: {batch_size: 32}
