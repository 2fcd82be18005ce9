description: >
  VAE-Frameskip (study Sec. 2.2): the VAE on stacks (o_t, o_t+8, o_t+16, o_t+24) spaced by the RL frame skip.
base: carracing/pretrain-vae
pretrain:
  spacing: 8
