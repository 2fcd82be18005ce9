description: >
  CPU-scale imitation/cartpole_swingup-knn: the quarter-width BYOL ResNet-18 of imitation/pretrain-byol-cartpole_swingup-quick on the dataset of
  imitation/cartpole_swingup-expert-quick, 5 evaluation episodes.
base: imitation/cartpole_swingup-knn
env: {action_repeat: 8}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
encoder: {width: 16, checkpoint: runs/imitation-cartpole_swingup-pretrain-byol-quick/latest}
imitate: {dataset: runs/imitation-cartpole_swingup-expert-quick}
eval_episodes: 5
run_name: imitation-cartpole_swingup-knn-quick
