#!/usr/bin/env bash
# issue 30: walker_walk DrQ at 100k frames x 2 seeds (batch 128, K = M = 1, bf16 by probe), one sweep per seed
# so the two can start and stop apart; re-running this script resumes each from its newest checkpoint
# (THREADS=2 gives a seed both cores once the other is done; that needs sweep.RUNTIME in the worktree: advance it
# with `git -C /work/drq-run checkout --detach <commit>` while no seed runs: no training code changed after 366839f).
set -euo pipefail
export MUJOCO_GL=egl PYTHONPATH=/work/drq-run/src
V=/work/main/.venv/bin/visrep
S=${1:?seed}
cd /work/drq-run
exec nice -n 5 $V sweep dmc/walker_walk-drq --seeds $S run_name=walker-drq-100k frames=100000 agent.batch_size=128 \
  agent.k_target=1 agent.m_q=1 precision=auto channels_last=true env.render=fast agent.diagnostics=true \
  checkpoint_every_frames=5000 keep_checkpoints=25 keep_replays=1 eval_every_frames=10000 torch_threads=${THREADS:-1} progress=false \
  --out /work/runs/walker-drq/seed$S --workers 1
