description: "AIC w/o L_trans (no topology distillation: trans_weight 0), the Fig. 6 ablation; otherwise as aic/highway-aic-resnet18-quick"
base: aic/highway-aic-resnet18-quick
agent: {trans_weight: 0.0}
