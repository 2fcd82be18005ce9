description: >
  CPU-scale imitation/cartpole_swingup-knn: the quarter-width BYOL ResNet-18 of imitation/pretrain-byol-cartpole_swingup-quick on the dataset of
  imitation/cartpole_swingup-expert-quick, 5 evaluation episodes.
base: imitation/cartpole_swingup-knn
encoder: {width: 16, checkpoint: runs/imitation-cartpole_swingup-pretrain-byol-quick/latest}
imitate: {dataset: runs/imitation-cartpole_swingup-expert-quick}
eval_episodes: 5
run_name: imitation-cartpole_swingup-knn-quick
