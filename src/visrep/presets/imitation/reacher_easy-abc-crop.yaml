description: >
  Augmented end-to-end BC (ABC, the study's Sec. 4.1): a ResNet-18 from scratch and the BC-MLP trained together by MSE, every batch
  augmented by crop+resize of a window of at least 76x76 of 84x84, 120k gradient steps on imitation/reacher_easy-expert. docs/methods/imitation.md
base: imitation/reacher_easy-bc
encoder: {name: resnet, depth: 18, feature_dim: 0, checkpoint: "", freeze: false}
agent: {augment: crop, crop_pixels: 8}
run_name: imitation-reacher_easy-abc-crop
