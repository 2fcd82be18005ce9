description: "AIC w/o L_trans (no topology distillation: trans_weight 0), the Fig. 6 ablation; otherwise as aic/highway-aic"
base: aic/highway-aic
agent: {trans_weight: 0.0}
