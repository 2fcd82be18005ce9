description: >
  Augmented end-to-end BC (ABC, the study's Sec. 4.1): a ResNet-18 from scratch and the BC-MLP trained together by MSE, every batch
  augmented by translation by at most 20 % of width / height, 120k gradient steps on imitation/walker_walk-expert. docs/methods/imitation.md
base: imitation/walker_walk-bc
encoder: {name: resnet, depth: 18, feature_dim: 0, checkpoint: "", freeze: false}
agent: {augment: translate, translate_frac: 0.2}
run_name: imitation-walker_walk-abc-translate
