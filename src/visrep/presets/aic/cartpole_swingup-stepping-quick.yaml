description: "Stepping decoupling (Fig. 7 baseline), one encoder and one frozen-encoder policy update per env step; otherwise as aic/cartpole_swingup-aic-quick"
base: aic/cartpole_swingup-aic-quick
alternate: {mode: stepping}
