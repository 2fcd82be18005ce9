description: tests and smoke checks - VINN nearest neighbour (L2, softmin over k=5) on a frozen random conv encoder over a fake-env expert dataset (give imitate.dataset=)
base: imitation/fake-bc-debug
agent: {name: knn}
