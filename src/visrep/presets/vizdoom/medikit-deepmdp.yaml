description: "DeepMDP on DQN (reward + latent transition losses on the Q network's z, one-hot actions) with ResNet-18 on ViZDoom medikit"
base: vizdoom/medikit-dqn
objective: {name: deepmdp}
