description: "Initial decoupling (Fig. 7 baseline): the encoder pretrained once by AIC's representation losses on the random-policy seed frames, then frozen; SAC (one policy update per env step) for the rest of the budget; otherwise as aic/highway-aic"
base: aic/highway-aic
alternate: {mode: initial, max_epochs: 20}
