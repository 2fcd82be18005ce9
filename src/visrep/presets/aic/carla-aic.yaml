description: "AIC with greedy bootstrapping on the study's CARLA highway (5 x 60-degree cameras stitched to 84x420, 3 frames, 20 vehicles, DBC reward), ResNet-18: the study's main setting, as aic/carla-aic-resnet18; needs a CARLA server (docs/methods/envs.md)"
base: aic/carla-aic-resnet18
