description: "SAC + auxiliary (AIC Eq. 12-13: reward, next-state and next-observation heads), the AIC study's Fig. 8 baseline, on highway-env; otherwise as aic/highway-sac"
base: aic/highway-sac
objective: {name: sac_aux}
