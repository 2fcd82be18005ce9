#!/usr/bin/env bash
# Fig. 9 (walker_walk BC loss curves) at the study's control rate, CPU scale, seed 1: the stages of
# `visrep reproduce imitation/table1-walker_walk-ar1` for BC on each encoder and both ABCs, two at a time
# (one thread each), then `visrep analyze` (bc_loss.png over the five runs).
set -euo pipefail
export MUJOCO_GL=egl PYTHONPATH=/work/fig9-run/src
V=/work/main/.venv/bin/visrep
R=/work/runs/fig9
Q="torch_threads=1 progress=false"
cd /work/fig9-run
newest() { ls -d "$1"/2*/ | tail -1; }
[ -n "$(ls $R/expert/imitation-walker_walk-expert-quick/seed1/2*/demos 2>/dev/null)" ] || \
$V expert imitation/walker_walk-expert-quick env.action_repeat=1 frames=100000 eval_every_frames=10000 \
   checkpoint_every_frames=25000 expert.episodes=10 $Q runs_dir=$R/expert
D=$(newest $R/expert/imitation-walker_walk-expert-quick/seed1)
for o in byol simclr vicreg; do
  [ -n "$(ls $R/pretrain/imitation-walker_walk-pretrain-$o-quick/seed1/2*/pretrain.json 2>/dev/null)" ] || \
  $V pretrain imitation/pretrain-$o-walker_walk-quick pretrain.dataset=$D $Q runs_dir=$R/pretrain &
  [ $o = simclr ] && wait
done; wait
enc() { newest $R/pretrain/imitation-walker_walk-pretrain-$1-quick/seed1; }
F="imitate.dataset=$D precision=auto channels_last=true env.action_repeat=1 seed=1 $Q"
$V train imitation/walker_walk-bc-quick $F encoder.checkpoint=$(enc byol) run_name=fig9-bc-byol runs_dir=$R/bc &
$V train imitation/walker_walk-bc-quick $F encoder.checkpoint=$(enc simclr) run_name=fig9-bc-simclr runs_dir=$R/bc &
wait
$V train imitation/walker_walk-bc-quick $F encoder.checkpoint=$(enc vicreg) run_name=fig9-bc-vicreg runs_dir=$R/bc &
$V train imitation/walker_walk-abc-crop-quick $F run_name=fig9-abc-crop runs_dir=$R/abc &
wait
$V train imitation/walker_walk-abc-translate-quick $F torch_threads=2 run_name=fig9-abc-translate runs_dir=$R/abc
$V analyze $(for r in $R/bc/fig9-bc-* $R/abc/fig9-abc-*; do newest $r/seed1; done) --out $R/analysis
echo FIG9 DONE
