"""Learning checks: they fail if the agent does not learn. The pixel one is slow (pytest -m slow)."""

import numpy as np
import pytest

from visrep import config, rundir
from visrep.train.evaluate import evaluate
from visrep.train.off_policy import OffPolicyTrainer


class RandomAgent:
    def __init__(self, space, seed=0):
        self.space, self.rng = space, np.random.default_rng(seed)

    def act(self, obs, step, eval_mode):
        return self.rng.uniform(self.space.low, self.space.high).astype(np.float32)


def train_and_compare(tmp_path, overrides):
    cfg = config.load("debug", [f"runs_dir={tmp_path}", "progress=false", *overrides])
    trainer = OffPolicyTrainer(cfg, rundir.create_run_dir(cfg))
    result = trainer.run()
    random_return = evaluate(RandomAgent(trainer.env.action_space), trainer.eval_env, 10, 0, 0)["return_mean"]
    return result["eval"]["return_mean"], random_return


def test_state_sac_learns_the_fake_reach_task(tmp_path):
    learned, random = train_and_compare(tmp_path, [
        "env.from_pixels=false", "env.frame_stack=1", "encoder.name=identity", "agent.augment=none",
        "agent.hidden_dim=64", "agent.batch_size=64", "frames=3000", "seed_frames=300",
        "eval_every_frames=3000", "eval_episodes=5", "checkpoint_every_frames=0", "torch_threads=1",
    ])
    # 50-step episodes, per-step reward in [0, 1]: a goal-seeking policy scores ~45, a random one ~30
    # measured: 48.3 vs 35.7 (seed 0); 28.4 with the reward dropped from the TD target
    assert learned > random + 8, (learned, random)


@pytest.mark.slow
def test_pixel_drq_learns_the_fake_reach_task(tmp_path):
    learned, random = train_and_compare(tmp_path, [
        "frames=6000", "seed_frames=500", "eval_every_frames=6000", "eval_episodes=5", "checkpoint_every_frames=0",
        "agent.batch_size=64", "agent.hidden_dim=128",
    ])
    assert learned > random + 8, (learned, random)
