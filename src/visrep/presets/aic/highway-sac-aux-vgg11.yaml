description: "The Fig. 8 grid: aic/highway-sac-aux with the study's VGG-11 encoder (flattened before the last pooling, 1024-d + LayerNorm), 200k frames"
base: aic/highway-sac-aux
encoder: {name: vgg, depth: 11, pool: before_last}
