description: "task-adaptation study: pixel SVEA on walker_walk from scratch, paper budget (500k frames)"
base: dmc/walker_walk-svea
env: {task: walker_walk}
encoder: {depth: 6}  # the report's appendix: "two more convolutional layers" on the four-layer trunk (docs/methods/transfer.md)
frames: 500000
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 100000
