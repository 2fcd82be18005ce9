description: "task-adaptation study: SAC from proprioceptive states on walker_run from scratch, paper budget (1000k frames)"
base: dmc/walker_walk-state-sac
env: {task: walker_run}
frames: 1000000
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 100000
