description: "SAC + DBC (Zhang et al. 2021: bisimulation metric + latent model losses, bisim_coef 0.5), an AIC baseline, on walker_walk, quick CPU scale (50k frames)"
base: aic/walker_walk-dbc
env: {render: fast}
agent: {batch_size: 64}
replay: {capacity: 50000}
frames: 50000
seed_frames: 2000
checkpoint_every_frames: 25000
device: cpu
