description: "DQN with the AIC study's Conv-4 encoder (four 3x3 convs, 1024-d + LayerNorm) on ViZDoom medikit"
base: vizdoom/medikit-dqn
encoder: {name: conv4}
