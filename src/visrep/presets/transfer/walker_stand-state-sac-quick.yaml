description: "SAC from proprioceptive states on walker_stand from scratch, quick CPU scale"
base: transfer/walker_stand-state-sac
frames: 100000
seed_frames: 5000
checkpoint_every_frames: 50000
