description: state-SAC expert on walker_walk at the visual-imitation study's scale (1M env frames; study expert return 934), action repeat 1 as the study's Stable-Baselines3 expert (one action per env step; the -quick presets keep the PlaNet rate), then 50 recorded episodes of 84x84 RGB + states
base: dmc/walker_walk-state-sac
env: {action_repeat: 1, size: 84}
frames: 1000000
checkpoint_every_frames: 100000
run_name: imitation-walker_walk-expert
expert: {episodes: 50, deterministic: true, size: 84, render: standard}
