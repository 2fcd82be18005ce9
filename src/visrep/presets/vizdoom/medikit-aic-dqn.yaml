description: "AIC on DQN (Q head on the momentum adaptor encoder, adaptors + Q head by the Huber TD loss, online encoder by topology distillation + dynamics heads with one-hot actions) with greedy bootstrapping and ResNet-18 on ViZDoom medikit (AIC study Sec. 4.3, Table 1), 1M frames"
base: vizdoom/medikit-dqn
paradigm: alternating
# a new agent name drops the base's agent keys: DQN's settings of vizdoom/medikit-dqn, restated
agent: {name: aic_dqn, batch_size: 32, lr: 1e-4, adaptor_lr: 1e-4, hidden_dim: 512, target_update_every: 1000, eps_init: 1.0, eps_final: 0.05, eps_steps: 25000, eval_eps: 0.05, double_q: true, dynamics_hidden_dim: 1024}
alternate: {mode: greedy, batch_size: 128, collect_frames: 20000, min_epochs: 2, max_epochs: 20, tolerance: 0.01, convergence_key: representation/loss, policy_updates: 5000, checkpoint_every_updates: 5000}
