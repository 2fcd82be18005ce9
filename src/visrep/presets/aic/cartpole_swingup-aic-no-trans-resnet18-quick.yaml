description: "AIC w/o L_trans (trans_weight 0), the Fig. 6 ablation; otherwise as aic/cartpole_swingup-aic-resnet18-quick"
base: aic/cartpole_swingup-aic-resnet18-quick
agent: {trans_weight: 0.0}
