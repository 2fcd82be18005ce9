# Published scales for normalised scores: score = (return - random) / (expert - random).
# expert: state-based SAC at 500k environment steps, CURL paper (Laskin et al. 2020), Table 1, "State SAC"
#   column (run by the CURL authors; see ../shared REFERENCES "Numbers to check against").
# random: measured here (visrep, 2026-12): uniform random actions in [min, max] of the action spec, action
#   repeat 1, 10 episodes of 1000 steps, dm_control task seeds 0-9; mean (std) over the episodes. DMC
#   rewards lie in [0, 1] per step, so every DMC return lies in [0, 1000].
# A task not listed here is reported in raw returns (its tables and figures say so).
dmc:
  source_expert: "CURL (Laskin et al. 2020) Table 1, state SAC, 500k steps"
  source_random: "measured by visrep: uniform random actions, 10 episodes x 1000 steps, seeds 0-9"
tasks:
  cartpole_swingup: {random: 21.9, random_std: 15.2, expert: 848}
  reacher_easy: {random: 37.8, random_std: 53.0, expert: 923}
  walker_walk: {random: 32.8, random_std: 4.5, expert: 948}
  cheetah_run: {random: 3.5, random_std: 1.2, expert: 795}
  finger_spin: {random: 1.2, random_std: 1.9, expert: 923}
  ball_in_cup_catch: {random: 88.8, random_std: 266.4, expert: 974}
