description: "InfoMax-Action (study Sec. 2.2, Eq. 1): InfoMax plus the image-action InfoNCE term."
base: carracing/pretrain-infomax
objective:
  action_weight: 1.0
