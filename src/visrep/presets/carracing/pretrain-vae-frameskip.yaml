description: >
  VAE-Frameskip (study Sec. 2.2): the VAE on stacks (o_t, o_t+k, o_t+2k, o_t+3k) spaced by the RL frame skip k the dataset was collected at (8 in Sec. 5.1, 6 in the tuned setting).
base: carracing/pretrain-vae
pretrain:
  spacing: 0  # 0: the dataset's frame skip, i.e. the RL frame skip it was collected at (study Sec. 3)
