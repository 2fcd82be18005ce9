description: "Stepping decoupling (Fig. 7 baseline): encoder by its objectives and policy on the frozen encoder, one update each per env step; otherwise as aic/highway-aic"
base: aic/highway-aic
alternate: {mode: stepping}
