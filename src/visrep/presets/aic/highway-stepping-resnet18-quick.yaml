description: "Stepping decoupling (Fig. 7 baseline): encoder by its objectives and policy on the frozen encoder, one update each per env step; otherwise as aic/highway-aic-resnet18-quick"
base: aic/highway-aic-resnet18-quick
alternate: {mode: stepping}
