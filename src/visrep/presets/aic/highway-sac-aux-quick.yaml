description: "CPU-scale SAC + auxiliary (AIC Eq. 12-13) on highway-env; otherwise as aic/highway-sac-quick"
base: aic/highway-sac-quick
objective: {name: sac_aux}
