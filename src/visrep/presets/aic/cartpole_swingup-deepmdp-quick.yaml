description: "SAC + DeepMDP (Gelada et al. 2019: reward + latent transition losses, the DBC code's form), an AIC baseline, on cartpole_swingup with the encoder and heads of aic/cartpole_swingup-aic-quick (Conv-4, 256-d, batch 64), CPU scale, 50k frames"
base: aic/cartpole_swingup-sac-quick
objective: {name: deepmdp}
