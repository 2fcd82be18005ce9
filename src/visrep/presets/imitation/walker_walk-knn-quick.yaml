description: >
  CPU-scale imitation/walker_walk-knn: the quarter-width BYOL ResNet-18 of imitation/pretrain-byol-walker_walk-quick on the dataset of
  imitation/walker_walk-expert-quick, 5 evaluation episodes.
base: imitation/walker_walk-knn
env: {action_repeat: 2}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
encoder: {width: 16, checkpoint: runs/imitation-walker_walk-pretrain-byol-quick/latest}
imitate: {dataset: runs/imitation-walker_walk-expert-quick}
eval_episodes: 5
run_name: imitation-walker_walk-knn-quick
