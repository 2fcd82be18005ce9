description: >
  VINN nearest neighbour over the frozen BYOL ResNet-18 embeddings of the 50 expert episodes of imitation/walker_walk-expert: L2,
  softmin over the k = 5 nearest (VINN), temperature 1; the study's four actors are agent.metric=l2|l1 x agent.weighting=soft|hard.
  No gradient steps: indexes once (embeddings cached by dataset and encoder hash) and evaluates 10 episodes. docs/methods/imitation.md
base: imitation/walker_walk-bc
agent: {name: knn, metric: l2, weighting: soft, k: 5, temperature: 1.0}
run_name: imitation-walker_walk-knn
