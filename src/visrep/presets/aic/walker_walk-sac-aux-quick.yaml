description: "SAC + auxiliary (AIC Eq. 12-13: reward, next-state and next-observation heads), the AIC study's Fig. 6 / 8 baseline, on walker_walk, quick CPU scale (50k frames)"
base: aic/walker_walk-sac-aux
env: {render: fast}
agent: {batch_size: 64}
replay: {capacity: 50000}
frames: 50000
seed_frames: 2000
checkpoint_every_frames: 25000
device: cpu
