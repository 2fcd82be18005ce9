description: "task-adaptation study: pixel SAC+AE on humanoid_stand from scratch, paper budget (500k frames)"
base: dmc/walker_walk-sacae
env: {task: humanoid_stand, camera: 2}  # the report's egocentric camera (humanoid.xml: back 0, side 1, egocentric 2)
encoder: {depth: 6}  # the report's appendix: "two more convolutional layers" on the four-layer trunk (docs/methods/transfer.md)
frames: 500000
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 100000
