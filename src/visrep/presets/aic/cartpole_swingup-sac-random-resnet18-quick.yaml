description: "Control for aic/mechanism-cartpole (issue 29): SAC on a frozen random encoder, the quarter-width ResNet-18 of aic/cartpole_swingup-sac-resnet18-quick and its 256-d head at initialisation, never trained (BatchNorm on its initial running statistics); only the actor and critic MLPs learn"
base: aic/cartpole_swingup-sac-resnet18-quick
encoder: {freeze: true}
