description: "AIC with greedy bootstrapping on the study's CARLA highway (5 x 60-degree cameras stitched to 84x420, 3 frames, 20 vehicles, DBC reward), ResNet-18; needs a CARLA server (docs/methods/envs.md)"
paradigm: alternating
env: {name: carla, host: localhost, port: 2000}
encoder: {name: resnet, depth: 18, pool: before_last}
agent: {name: aic, batch_size: 128}
replay: {capacity: 100000}
alternate: {mode: greedy, collect_frames: 10000, min_epochs: 2, max_epochs: 20, tolerance: 0.01, convergence_key: representation/loss, policy_updates: 10000, checkpoint_every_updates: 5000}
frames: 200000
seed_frames: 10000
eval_every_frames: 10000
eval_episodes: 10
checkpoint_every_frames: 50000
device: auto
