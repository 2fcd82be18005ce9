description: "SAC + DBC (Zhang et al. 2021: bisimulation metric + latent model losses, bisim_coef 0.5), an AIC baseline, on cartpole_swingup with the encoder and heads of aic/cartpole_swingup-aic-quick (Conv-4, 256-d, batch 64), CPU scale, 50k frames"
base: aic/cartpole_swingup-sac-quick
objective: {name: dbc, bisim_weight: 0.5}
