description: >
  carracing/ppo-infomax-action at the decoupling study's tuned setting (Sec. 5.2: "The buffer is reduced from 5000 to
  2000 and frame-skip from eight to six"), the setting of its Tables 1-2 and Fig. 5.
base: carracing/ppo-infomax-action
env: {frame_skip: 6}
agent: {rollout_steps: 2000}
encoder: {checkpoint: runs/carracing-pretrain-infomax-action-tuned/latest}
