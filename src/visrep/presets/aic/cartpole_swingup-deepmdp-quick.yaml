description: "SAC + DeepMDP (Gelada et al. 2019: reward + latent transition losses, the DBC code's form), an AIC baseline, on cartpole_swingup, quick CPU scale (50k frames)"
base: aic/cartpole_swingup-deepmdp
env: {render: fast}
agent: {batch_size: 64}
replay: {capacity: 50000}
frames: 50000
seed_frames: 2000
checkpoint_every_frames: 25000
device: cpu
