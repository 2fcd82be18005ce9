description: "SAC + auxiliary (AIC Eq. 12-13) with the quarter-width ResNet-18 of aic/cartpole_swingup-sac-resnet18-quick, CPU scale, 50k frames"
base: aic/cartpole_swingup-sac-resnet18-quick
objective: {name: sac_aux}
