description: "Initial decoupling (Fig. 7 baseline): one representation stage on the random-policy seed frames (5k here), then a frozen encoder and one policy update per env step; otherwise as aic/highway-aic-quick"
base: aic/highway-aic-quick
alternate: {mode: initial, max_epochs: 10}
seed_frames: 5000
