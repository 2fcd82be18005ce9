description: "SAC + DeepMDP (Gelada et al. 2019: reward + latent transition losses, the DBC code's form), an AIC baseline, on cartpole_swingup with the pixel SAC preset's settings (4-layer conv, 50-d), 500k frames"
base: dmc/cartpole_swingup-sac
objective: {name: deepmdp}
