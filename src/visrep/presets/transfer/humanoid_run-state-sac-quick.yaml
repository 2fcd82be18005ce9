description: "SAC from proprioceptive states on humanoid_run from scratch, quick CPU scale"
base: transfer/humanoid_run-state-sac
frames: 100000
seed_frames: 5000
checkpoint_every_frames: 50000
