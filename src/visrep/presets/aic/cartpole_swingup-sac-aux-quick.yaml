description: "SAC + auxiliary (AIC Eq. 12-13: reward, next-state and next-observation heads), the AIC study's Fig. 6 / 8 baseline, on cartpole_swingup with the encoder and heads of aic/cartpole_swingup-aic-quick (Conv-4, 256-d, batch 64), CPU scale, 50k frames"
base: aic/cartpole_swingup-sac-quick
objective: {name: sac_aux}
