#!/usr/bin/env bash
# issue 29: AIC on DQN with initial decoupling (the eighteenth session's runs) and one change, the reward
# heads' targets scaled by 0.01 (events +-100 -> +-1; the reward loss held ~150-180 and gave f^o its largest
# gradient in those runs). 4 seeds, fp32, one thread. Resumable. Waits for controls.sh to finish first.
set -euo pipefail
export MUJOCO_GL=egl PYTHONPATH=/work/ctl-run/src
V=/work/main/.venv/bin/visrep
while pgrep -f "bash controls.sh" > /dev/null; do sleep 30; done
cd /work/ctl-run
$V sweep vizdoom/medikit-aic-dqn-quick --seeds 1-4 eval_episodes=10 torch_threads=1 precision=fp32 \
  alternate.mode=initial alternate.max_epochs=10 seed_frames=10000 agent.reward_scale=0.01 \
  --out /work/runs/viz-initial-rs --workers 1
