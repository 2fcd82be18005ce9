#!/usr/bin/env bash
# Fig. 10 (reacher_easy, action repeat 1, CPU scale) for the other methods, on the same expert dataset as
# docs/figures/imitation-fig10-reacher-ar1 (VICReg + NN-Euclidean-Soft): BYOL and SimCLR + NN-Euclidean-Soft,
# and ABC-crop end to end; then `visrep analyze` on the three runs. Two jobs at a time, one thread each.
set -euo pipefail
export MUJOCO_GL=egl PYTHONPATH=/work/fig9-run/src
V=/work/main/.venv/bin/visrep
R=/work/runs/fig10
Q="torch_threads=1 progress=false"
cd /work/fig9-run
newest() { ls -d "$1"/2*/ | tail -1; }
D=$(newest $R/expert/imitation-reacher_easy-expert-quick/seed1)
F="imitate.dataset=$D env.action_repeat=1 seed=1 $Q"
[ -n "$(ls $R/more/abc/fig10-abc-crop/seed1/2*/checkpoints 2>/dev/null)" ] || \
$V train imitation/reacher_easy-abc-crop-quick $F precision=auto channels_last=true run_name=fig10-abc-crop \
   runs_dir=$R/more/abc &
for o in byol simclr; do
  [ -n "$(ls $R/more/pretrain/imitation-reacher_easy-pretrain-$o-quick/seed1/2*/pretrain.json 2>/dev/null)" ] || \
  $V pretrain imitation/pretrain-$o-reacher_easy-quick pretrain.dataset=$D $Q runs_dir=$R/more/pretrain
  E=$(newest $R/more/pretrain/imitation-reacher_easy-pretrain-$o-quick/seed1)
  $V train imitation/reacher_easy-knn-quick $F encoder.checkpoint=$E agent.metric=l2 agent.weighting=soft \
     run_name=fig10-knn-$o runs_dir=$R/more/knn
done
wait
$V analyze $(newest $R/more/knn/fig10-knn-byol/seed1) $(newest $R/more/knn/fig10-knn-simclr/seed1) \
   $(newest $R/more/abc/fig10-abc-crop/seed1) --out $R/more/analysis
echo FIG10-MORE DONE
