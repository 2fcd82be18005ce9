description: "The Fig. 8 grid: aic/highway-sac with the study's ResNet-18 encoder (flattened before the last pooling, 1024-d + LayerNorm), 200k frames"
base: aic/highway-sac
encoder: {name: resnet, depth: 18, pool: before_last}
