# The visual-imitation study's Table 1 (../shared/papers/004_a20bdd7fe3a8f97b.txt, Sec. 5.2, Table 1):
# final evaluation return, mean (± std) over 3 seeds, on DMC from 84x84 pixels; 50 expert episodes.
# Rows: [encoder, actor, walker_walk mean, std, cartpole_swingup mean, std, reacher_easy mean, std].
source: "visual-imitation study (VINN reproduction on DMC), Table 1"
seeds: 3
tasks: [walker_walk, cartpole_swingup, reacher_easy]
rows:
  - [BYOL, BC, 75, 61, 124, 47, 67, 44]
  - [BYOL, NN-Manhattan-Soft, 24, 3, 100, 71, 70, 62]
  - [BYOL, NN-Euclidean-Soft, 29, 8, 99, 68, 107, 57]
  - [BYOL, NN-Manhattan-Hard, 32, 11, 98, 70, 75, 71]
  - [BYOL, NN-Euclidean-Hard, 29, 9, 100, 71, 120, 51]
  - [SIMCLR, BC, 28, 5, 102, 31, 100, 74]
  - [SIMCLR, NN-Manhattan-Soft, 33, 11, 126, 69, 57, 49]
  - [SIMCLR, NN-Euclidean-Soft, 29, 4, 170, 11, 41, 21]
  - [SIMCLR, NN-Manhattan-Hard, 38, 11, 126, 68, 90, 29]
  - [SIMCLR, NN-Euclidean-Hard, 29, 9, 100, 71, 120, 51]
  - [VICREG, BC, 28, 2, 164, 30, 127, 78]
  - [VICREG, NN-Manhattan-Soft, 29, 2, 166, 8, 123, 68]
  - [VICREG, NN-Euclidean-Soft, 28, 8, 21, 20, 108, 89]
  - [VICREG, NN-Manhattan-Hard, 28, 4, 164, 7, 120, 83]
  - [VICREG, NN-Euclidean-Hard, 29, 6, 100, 62, 124, 109]
  - [End-to-End, Augmented-BC-Crop, 115, 31, 75, 1, 407, 317]
  - [End-to-End, Augmented-BC-Translate, 169, 55, 119, 79, 180, 235]
  - [Proprioceptive, SAC, 934, 47, 808, 15, 937, 18]
