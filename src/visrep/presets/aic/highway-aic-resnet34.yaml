description: "The Fig. 8 grid: aic/highway-aic with the study's ResNet-34 encoder (flattened before the last pooling, 1024-d + LayerNorm), 200k frames"
base: aic/highway-aic
encoder: {name: resnet, depth: 34, pool: before_last}
