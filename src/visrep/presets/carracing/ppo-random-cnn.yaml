description: "Random-CNN baseline (study Sec. 4): the 6-conv encoder frozen at its random initialisation."
base: carracing/ppo-raw
encoder:
  name: conv6
  freeze: true
