description: "SAC + DBC (Zhang et al. 2021: bisimulation metric + latent model losses, bisim_coef 0.5), an AIC baseline, on cartpole_swingup with the pixel SAC preset's settings (4-layer conv, 50-d), 500k frames"
base: dmc/cartpole_swingup-sac
objective: {name: dbc, bisim_weight: 0.5}
