description: "CURL on the DQN critic (InfoNCE between crops, momentum key encoder, loss added to the TD loss) with ResNet-18 on ViZDoom medikit"
base: vizdoom/medikit-dqn
objective: {name: curl}
