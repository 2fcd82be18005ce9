description: "pixel SVEA on walker_run from scratch, quick CPU scale"
base: transfer/walker_run-svea
env: {render: fast}
agent: {batch_size: 64}
replay: {capacity: 50000}
frames: 50000
seed_frames: 2000
checkpoint_every_frames: 25000
device: cpu
