description: "SAC from proprioceptive states on walker_run from scratch, quick CPU scale"
base: transfer/walker_run-state-sac
frames: 100000
seed_frames: 5000
checkpoint_every_frames: 50000
