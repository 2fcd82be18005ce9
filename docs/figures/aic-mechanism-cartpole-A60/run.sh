#!/usr/bin/env bash
# issue 29: arm A of aic/mechanism-cartpole (SAC, Conv-4, the one arm still rising at 30k) to 60k frames, 5 seeds,
# fresh (the 30k run dirs were lost with a change of machine kind); the item's settings, eval every 5k frames
# (so the 30k point is on the way); re-running this resumes. One thread a trial; WORKERS=2 runs two side by side.
set -euo pipefail
export MUJOCO_GL=egl PYTHONPATH=/work/drq-run/src
cd /work/drq-run
exec /work/main/.venv/bin/visrep sweep aic/cartpole_swingup-sac-quick --seeds 1-5 frames=60000 precision=fp32 \
  channels_last=true trajectory_every_frames=2500 torch_threads=1 --keep-replay --out /work/runs/mech-A60 --workers ${WORKERS:-1}
