#!/usr/bin/env bash
# Fig. 10 (reacher_easy) at the study's control rate, CPU scale: expert -> VICReg -> kNN L2-soft -> analyze
set -euo pipefail
export MUJOCO_GL=egl PYTHONPATH=/work/ar1-run/src
V=/work/main/.venv/bin/visrep
R=/work/runs/fig10
cd /work/ar1-run
$V expert imitation/reacher_easy-expert-quick env.action_repeat=1 frames=100000 eval_every_frames=10000 \
   checkpoint_every_frames=25000 expert.episodes=10 torch_threads=1 progress=false runs_dir=$R/expert
D=$(ls -d $R/expert/imitation-reacher_easy-expert-quick/seed1/2*/ | tail -1)
$V pretrain imitation/pretrain-vicreg-reacher_easy-quick pretrain.dataset=$D torch_threads=1 progress=false runs_dir=$R/pretrain
E=$(ls -d $R/pretrain/imitation-reacher_easy-pretrain-vicreg-quick/seed1/2*/ | tail -1)
$V train imitation/reacher_easy-knn-quick imitate.dataset=$D encoder.checkpoint=$E agent.metric=l2 agent.weighting=soft \
   env.action_repeat=1 seed=1 torch_threads=1 progress=false runs_dir=$R/knn
K=$(ls -d $R/knn/imitation-reacher_easy-knn-quick/seed1/2*/ | tail -1)
$V analyze $K --out $R/analysis
echo FIG10 DONE
