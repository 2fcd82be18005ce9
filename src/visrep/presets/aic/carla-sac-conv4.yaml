description: "The Fig. 8 grid on the study's CARLA highway (5 x 60-degree cameras stitched to 84x420, 3 frames, 20 vehicles, DBC reward): aic/highway-sac (Conv-4) against a CARLA server (docs/methods/envs.md)"
base: aic/highway-sac
env: {name: carla, host: localhost, port: 2000}
