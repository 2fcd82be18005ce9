description: "SAC + auxiliary (AIC Eq. 12-13: reward, next-state and next-observation heads), the AIC study's Fig. 6 / 8 baseline, on walker_walk with the pixel SAC preset's settings (4-layer conv, 50-d), 500k frames"
base: dmc/walker_walk-sac
objective: {name: sac_aux}
