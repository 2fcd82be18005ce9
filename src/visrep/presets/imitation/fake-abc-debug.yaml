description: tests and smoke checks - augmented end-to-end BC (translate) on a fake-env expert dataset (give imitate.dataset=), seconds on CPU
base: imitation/fake-bc-debug
encoder: {name: conv, depth: 2, channels: 8, feature_dim: 16, freeze: false}
agent: {augment: translate}
