#!/usr/bin/env bash
# issue 29 controls: SAC on a frozen random ResNet-18/4 (arm F, the mechanism item's settings, 30k frames, 5 seeds),
# then DQN on a frozen random ResNet-18/4 on VizDoom medikit (the AIC-on-DQN runs' settings, 4 seeds). Resumable.
set -euo pipefail
export MUJOCO_GL=egl PYTHONPATH=/work/ctl-run/src
V=/work/main/.venv/bin/visrep
cd /work/ctl-run
$V sweep aic/cartpole_swingup-sac-random-resnet18-quick --seeds 1-5 frames=30000 precision=fp32 channels_last=true \
  trajectory_every_frames=2500 torch_threads=1 --out /work/runs/mech-F --workers 1
$V sweep vizdoom/medikit-dqn-random-quick --seeds 1-4 eval_episodes=10 torch_threads=1 precision=fp32 \
  --out /work/runs/vizdoom-dqn-random --workers 1
