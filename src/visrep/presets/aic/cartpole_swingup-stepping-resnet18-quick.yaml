description: "Stepping decoupling (Fig. 7 baseline), one encoder and one frozen-encoder policy update per env step; otherwise as aic/cartpole_swingup-aic-resnet18-quick"
base: aic/cartpole_swingup-aic-resnet18-quick
alternate: {mode: stepping}
