"""Study instruments (train/instruments.py) and gradient taps (visrep/taps.py): an instrument from
outside the package plugs into a run through the loop, keeps its state across a resume, sees every
reward and adds columns to the logged rows; a tap reads the gradient before clipping and changes no
value; the same steps give the same numbers with or without a tap."""

from __future__ import annotations

import csv
import gc

import pytest
import torch
from torch import nn

from visrep import config, rundir, taps
from visrep.step import guarded_step
from visrep.train import instruments, off_policy

FAST = ["progress=false", "tensorboard=false"]


class Counter(instruments.Instrument):
    """Counts rewards and rows; its count rides in the checkpoint."""

    key = "test_counter"

    def __init__(self):
        self.rewards, self.rows, self.started, self.closed, self.safe_points = 0, 0, [], False, 0

    def start(self, session, agent, resumed):
        self.started.append(resumed)

    def observe_reward(self, reward):
        self.rewards += 1

    def columns(self, frame, means, bar=None):
        self.rows += 1
        return {"test/rewards_seen": float(self.rewards)}

    def safe_point(self, session, agent):
        self.safe_points += 1

    def state_dict(self):
        return {"rewards": self.rewards}

    def load_state_dict(self, state):
        self.rewards = int(state["rewards"])

    def close(self):
        self.closed = True


@pytest.fixture
def counter():
    made: list[Counter] = []

    def factory(cfg, agent, action_repeat):
        made.append(Counter())
        return made[-1]

    instruments.register(factory)
    yield made
    instruments.FACTORIES.remove(factory)


def test_an_instrument_from_outside_sees_every_step_adds_columns_and_survives_a_resume(tmp_path, counter):
    cfg = config.load("debug", [f"runs_dir={tmp_path}", *FAST, "frames=500", "checkpoint_every_frames=250"])
    run_dir = rundir.create_run_dir(cfg)
    off_policy.run(cfg, run_dir)
    first = counter[0]
    assert first.started == [False] and first.closed and first.safe_points > 0
    # the debug env's episodes are 50 agent steps (action repeat 1): one train row per episode
    assert first.rewards == 500 and first.rows == 10
    rows = list(csv.DictReader((run_dir / "train.csv").open()))
    assert [float(r["test/rewards_seen"]) for r in rows] == [50.0 * (i + 1) for i in range(10)]
    # extend the run: the count resumes from the checkpoint at frame 500, not from 0
    cfg2 = rundir.load_run_config(run_dir, ["frames=750"])
    off_policy.run(cfg2, run_dir, resume=True)
    second = counter[1]
    assert second.started == [True] and second.rewards == 750
    rows = list(csv.DictReader((run_dir / "train.csv").open()))
    assert float(rows[-1]["test/rewards_seen"]) == 750.0 and len(rows) == 15


def test_a_tap_reads_the_gradient_before_clipping_and_changes_no_value():
    def run(tapped: bool) -> tuple[torch.Tensor, list[torch.Tensor]]:
        torch.manual_seed(0)
        net = nn.Linear(4, 3)
        opt = torch.optim.SGD(net.parameters(), lr=0.1)
        seen: list[torch.Tensor] = []
        if tapped:
            taps.tap_gradient(net.weight, lambda w: (seen.append(w.grad.clone()), {"test/tap": 1.0})[1])
        x = torch.randn(8, 4)
        loss = (net(x) ** 2).sum()
        expected = torch.autograd.grad(loss, net.weight, retain_graph=True)[0]
        metrics = guarded_step([opt], loss, "loss", "a test", grad_clip=1e-3)
        assert metrics == ({"test/tap": 1.0} if tapped else {})
        return net.weight.detach().clone(), [expected, *seen]

    plain, _ = run(False)
    tapped, (expected, *seen) = run(True)
    assert torch.equal(plain, tapped)  # the tap changed nothing
    assert len(seen) == 1 and torch.allclose(seen[0], expected)  # unclipped (clip 1e-3 would shrink it)


def test_a_tap_goes_with_its_parameter_and_can_be_removed():
    net = nn.Linear(2, 2)
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    remove = taps.tap_gradient(net.weight, lambda w: {"test/tap": 1.0})
    assert taps.read_taps([opt]) == {"test/tap": 1.0}
    remove()
    assert taps.read_taps([opt]) == {}
    taps.tap_gradient(net.bias, lambda w: {"test/tap": 2.0})
    key = id(net.bias)
    del net, opt
    gc.collect()
    assert key not in taps._TAPS  # the tap does not keep the model alive


def test_oscillation_instrument_is_off_without_a_window_or_a_conv_layer():
    cfg = config.load("debug", FAST)
    assert instruments.Oscillation.from_config(cfg, None, 1) is None
    on = config.load("debug", [*FAST, "agent.oscillation_window=3"])
    assert instruments.Oscillation.from_config(on, None, 1).window == 3

    class StateAgent:
        def parts(self):
            return {"encoder": nn.Linear(3, 3)}

    assert instruments.Oscillation(3).attach(StateAgent()) is None  # state SAC: nothing to meter
