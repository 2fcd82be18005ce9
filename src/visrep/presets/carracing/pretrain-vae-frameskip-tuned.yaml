description: "carracing/pretrain-vae-frameskip on the tuned setting's frames (carracing/collect-ppo-tuned: along a Raw-Pixel PPO run at frame skip 6; Sec. 5.2)"
base: carracing/pretrain-vae-frameskip
pretrain: {dataset: runs/carracing-collect-ppo-tuned/latest/dataset.npz}
