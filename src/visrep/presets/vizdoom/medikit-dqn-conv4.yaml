description: "DQN with the AIC study's Conv-4 encoder (four 3x3 convs, flattened) on ViZDoom medikit, with the 256-d LayerNorm head of vizdoom/medikit-dqn's ResNet-18 (the study's 1024-d head: encoder.feature_dim=1024, a 40M-weight Linear at 84x84), so the two differ in the trunk only"
base: vizdoom/medikit-dqn
encoder: {name: conv4, feature_dim: 256}
