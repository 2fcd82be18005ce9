description: "Control for AIC on DQN (issue 29): vizdoom/medikit-dqn-quick on a frozen random encoder, its quarter-width ResNet-18 and 256-d head at initialisation, never trained (BatchNorm on its initial running statistics); only the Q head learns"
base: vizdoom/medikit-dqn-quick
encoder: {freeze: true}
