description: "Stepping decoupling (Fig. 7 baseline): encoder by its objectives and policy on the frozen encoder, one update each per env step; otherwise as aic/highway-aic-resnet18"
base: aic/highway-aic-resnet18
alternate: {mode: stepping}
