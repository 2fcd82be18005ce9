description: >
  CPU-scale imitation/reacher_easy-knn: the quarter-width BYOL ResNet-18 of imitation/pretrain-byol-reacher_easy-quick on the dataset of
  imitation/reacher_easy-expert-quick, 5 evaluation episodes.
base: imitation/reacher_easy-knn
env: {action_repeat: 4}  # CPU scale at the PlaNet rate (the study's protocol, action repeat 1, is the paper preset)
encoder: {width: 16, checkpoint: runs/imitation-reacher_easy-pretrain-byol-quick/latest}
imitate: {dataset: runs/imitation-reacher_easy-expert-quick}
eval_episodes: 5
run_name: imitation-reacher_easy-knn-quick
