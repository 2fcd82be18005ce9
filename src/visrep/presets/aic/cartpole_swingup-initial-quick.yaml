description: "Initial decoupling (Fig. 7 baseline) on cartpole_swingup: one representation stage on 10k random-policy frames, then the encoder frozen and one policy update per env step; otherwise as aic/cartpole_swingup-aic-quick"
base: aic/cartpole_swingup-aic-quick
alternate: {mode: initial, max_epochs: 10}
seed_frames: 10000
