description: "SVEA on the DQN critic (Eq. 10: Q on [shift(s), conv(shift(s))] against the shifted-next target, alpha = beta = 0.5) with ResNet-18 on ViZDoom medikit"
base: vizdoom/medikit-dqn
agent: {augment: shift, svea: true, svea_augment: conv, svea_alpha: 0.5, svea_beta: 0.5}
