"""The fast state-SAC update (accel/mlp_update.py, accel/optim.py; issue 19).

``functional`` is the module path's arithmetic to the last bit (update, acting, a whole run);
``compiled`` is close to it; ``mlp_precision=bf16`` touches only the wide layers; ``adam_step`` is
``opt.step()`` bit for bit, also after a resume; the config refuses what the fast path does not do.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from visrep.accel import adam_step, mlp_update
from visrep.agents.sac import SAC, SACConfig
from visrep.cli import main
from visrep.encoders.conv import ConvConfig, make_conv
from visrep.encoders.identity import IdentityConfig, make_identity
from visrep.errors import ConfigError
from visrep.types import Batch

STATE, SPACE = (5,), gym.spaces.Box(-1, 1, (2,), np.float32)


def state_sac(seed: int = 0, hidden: int = 32, **kw) -> SAC:
    torch.manual_seed(seed)
    kw = {"critic_target_update_every": 1, "actor_update_every": 1, **kw}
    cfg = SACConfig(batch_size=16, hidden_dim=hidden, **kw)
    return SAC(cfg, make_identity(IdentityConfig(), STATE), STATE, SPACE, torch.device("cpu"))


def batches(n: int = 6, size: int = 16) -> list[Batch]:
    g = torch.Generator().manual_seed(3)
    return [Batch(obs=torch.randn(size, 5, generator=g), action=torch.rand(size, 2, generator=g) * 2 - 1,
                  reward=torch.rand(size, 1, generator=g), discount=torch.full((size, 1), 0.99),
                  next_obs=torch.randn(size, 5, generator=g)) for _ in range(n)]


def run_updates(agent: SAC, data: list[Batch]) -> tuple[list[dict], list[np.ndarray]]:
    torch.manual_seed(7)
    metrics = [agent.update(b, step) for step, b in enumerate(data, start=1)]
    obs = np.linspace(-1, 1, 5).astype(np.float32)
    actions = [agent.act(obs, 0, eval_mode=False), agent.act(obs, 0, eval_mode=True)]
    return metrics, actions


def tensors(agent: SAC) -> dict[str, torch.Tensor]:
    state = agent.state_dict()
    out = {}
    for part in ("critic", "critic_target", "actor"):
        out.update({f"{part}.{k}": v for k, v in state[part].items()})
    for name in ("critic_opt", "actor_opt", "alpha_opt"):
        for pid, s in state[name]["state"].items():
            out.update({f"{name}.{pid}.{k}": v for k, v in s.items()})
    out["log_alpha"] = state["log_alpha"]
    return out


def test_functional_update_is_the_module_path_to_the_last_bit():
    data = batches()
    ref, fast = state_sac(), state_sac(update_path="functional")
    ref_metrics, ref_actions = run_updates(ref, data)
    metrics, actions = run_updates(fast, data)
    assert metrics == ref_metrics
    assert all(np.array_equal(a, b) for a, b in zip(actions, ref_actions))
    a, b = tensors(ref), tensors(fast)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a), [k for k in a if not torch.equal(a[k], b[k])]


def test_functional_update_respects_the_actor_and_target_cadence():
    data = batches()
    kw = {"actor_update_every": 2, "critic_target_update_every": 3}
    ref, fast = state_sac(**kw), state_sac(update_path="functional", **kw)
    torch.manual_seed(1)
    ref_metrics = [ref.update(b, step) for step, b in enumerate(data, start=1)]
    torch.manual_seed(1)
    metrics = [fast.update(b, step) for step, b in enumerate(data, start=1)]
    # the cadence counts updates from 0 (not the env step passed): actor at updates 0, 2, ...
    assert metrics == ref_metrics and "actor/loss" in metrics[0] and "actor/loss" not in metrics[1]
    assert all(torch.equal(x, y) for x, y in zip(tensors(ref).values(), tensors(fast).values()))


def test_the_fast_path_trains_only_what_the_module_path_trains():
    """Gradient flow: the critic step moves the critic (not the actor or alpha), the actor step the actor
    and log alpha (not the critic), the target only by the EMA."""
    agent = state_sac(update_path="functional")
    fast, b = agent.fast, batches(1)[0]
    before = {k: v.clone() for k, v in tensors(agent).items()}
    grads, loss, _, _ = fast.critic(b.obs, b.action, b.reward, b.discount, b.next_obs, torch.randn(16, 2))
    assert len(grads) == len(fast.critic_params) and all(g.abs().sum() > 0 for g in grads[::2])
    actor_grads, alpha_grad, *_ = fast.actor_alpha(b.obs, torch.randn(16, 2))
    assert all(g.abs().sum() > 0 for g in actor_grads[::2]) and alpha_grad.abs() > 0
    assert all(torch.equal(before[k], v) for k, v in tensors(agent).items())  # computing grads changes nothing
    agent.update(b, step=1)
    after = tensors(agent)
    moved = {k for k in before if not torch.equal(before[k], after[k])}
    assert any(k.startswith("critic.") for k in moved) and any(k.startswith("actor.") for k in moved)
    assert "log_alpha" in moved and any(k.startswith("critic_target.") for k in moved)
    target, source = agent.critic_target.q1[0].weight, agent.critic.q1[0].weight
    old = before["critic_target.q1.0.weight"]
    assert torch.allclose(target, old + agent.cfg.critic_tau * (source - old), atol=1e-7)


def test_a_whole_run_through_the_cli_gives_the_same_rows(tmp_path):
    """The equality test of issue 19: same seed, same returns, modules vs functional, through `visrep train`."""
    base = ["train", "debug", "env.from_pixels=false", "encoder.name=identity", "agent.augment=none",
            "frames=600", "seed_frames=200", "eval_every_frames=300", "progress=false", "tensorboard=false"]
    results = []
    for path in ("modules", "functional"):
        out = tmp_path / path
        assert main([*base, f"agent.update_path={path}", f"runs_dir={out}"]) == 0
        run_dir = next(Path(out).glob("*/seed1/*"))
        rows = {kind: list(csv.DictReader((run_dir / f"{kind}.csv").open())) for kind in ("eval", "train")}
        for row in rows["train"]:
            row.pop("fps")
        results.append(rows)
    assert len(results[0]["eval"]) == 3 and results[0] == results[1]


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_compiled_update_is_close_to_the_eager_one(precision, capsys):
    data = batches(4, size=32)
    eager = state_sac(hidden=64, update_path="functional", mlp_precision=precision)
    compiled = state_sac(hidden=64, update_path="compiled", mlp_precision=precision)
    m_eager, a_eager = run_updates(eager, data)
    m_compiled, a_compiled = run_updates(compiled, data)
    assert compiled.fast.path == "compiled", capsys.readouterr().err  # compiled, not fallen back
    assert compiled.fast.compile_seconds > 0
    for x, y in zip(m_eager, m_compiled):
        assert x.keys() == y.keys()
        assert all(abs(x[k] - y[k]) <= 1e-4 * (1 + abs(x[k])) for k in x), (x, y)
    for k, v in tensors(eager).items():
        assert torch.allclose(v, tensors(compiled)[k], rtol=1e-4, atol=1e-5), k


def test_a_failing_compiler_falls_back_to_the_eager_functions(monkeypatch, capsys):
    def broken(*args, **kwargs):
        raise RuntimeError("no C++ compiler here")

    monkeypatch.setattr(mlp_update, "_compile_flat", broken)
    data = batches(3)
    ref, agent = state_sac(update_path="functional"), state_sac(update_path="compiled")
    (m_ref, a_ref), (m_agent, a_agent) = run_updates(ref, data), run_updates(agent, data)
    assert agent.fast.path == "functional" and m_agent == m_ref
    assert all(np.array_equal(x, y) for x, y in zip(a_ref, a_agent))
    err = capsys.readouterr().err
    assert err.count("compiling the state-SAC update failed") == 1 and "no C++ compiler here" in err
    assert all(torch.equal(x, y) for x, y in zip(tensors(ref).values(), tensors(agent).values()))


def test_bf16_runs_only_the_wide_layers_in_bf16():
    g = torch.Generator().manual_seed(0)
    layers = [(torch.randn(64, 6, generator=g), torch.randn(64, generator=g)),
              (torch.randn(64, 64, generator=g) / 8, torch.randn(64, generator=g)),
              (torch.randn(1, 64, generator=g) / 8, torch.randn(1, generator=g))]
    x = torch.randn(32, 6, generator=g)
    fp32, bf16 = mlp_update.mlp_forward(layers, x, None), mlp_update.mlp_forward(layers, x, torch.bfloat16)
    assert bf16.dtype == torch.float32 and not torch.equal(fp32, bf16)
    assert torch.allclose(fp32, bf16, rtol=0.05, atol=0.05)
    thin = [layers[0], (torch.randn(1, 64, generator=g), torch.zeros(1))]  # no layer has both sides >= 64
    assert torch.equal(mlp_update.mlp_forward(thin, x, None), mlp_update.mlp_forward(thin, x, torch.bfloat16))


def test_auto_precision_follows_the_probe(monkeypatch):
    monkeypatch.setattr(mlp_update, "bf16_is_fast", lambda device_type="cpu", n=256: False)
    assert mlp_update.resolve_precision("auto", torch.device("cpu")) is None
    monkeypatch.setattr(mlp_update, "bf16_is_fast", lambda device_type="cpu", n=256: True)
    assert mlp_update.resolve_precision("auto", torch.device("cpu")) is torch.bfloat16
    assert mlp_update.resolve_precision("fp32", torch.device("cpu")) is None
    assert mlp_update.resolve_precision("bf16", torch.device("cpu")) is torch.bfloat16


def test_adam_step_is_optimizer_step_bit_for_bit_also_after_a_resume():
    torch.manual_seed(0)
    nets = [torch.nn.Linear(7, 5), torch.nn.Linear(7, 5)]
    nets[1].load_state_dict(nets[0].state_dict())
    opts = [torch.optim.Adam(n.parameters(), lr=1e-2, betas=(0.8, 0.9), weight_decay=0.01, fused=True) for n in nets]

    def step(i: int, how) -> None:
        x = torch.randn(3, 7, generator=torch.Generator().manual_seed(i))
        opts[how].zero_grad()
        nets[how](x).pow(2).sum().backward()
        opts[how].step() if how == 0 else adam_step(opts[1])

    for i in range(4):
        step(i, 0)
        step(i, 1)
    buffer = io.BytesIO()
    torch.save(opts[1].state_dict(), buffer)  # a checkpoint of the fast optimizer, reloaded (new state tensors)
    buffer.seek(0)
    opts[1].load_state_dict(torch.load(buffer, weights_only=True))
    for i in range(4, 7):
        step(i, 0)
        step(i, 1)
    for p, q in zip(nets[0].parameters(), nets[1].parameters()):
        assert torch.equal(p, q)
    for p, q in zip(nets[0].parameters(), nets[1].parameters()):
        s0, s1 = opts[0].state[p], opts[1].state[q]
        assert all(torch.equal(s0[k], s1[k]) for k in ("step", "exp_avg", "exp_avg_sq"))


def test_adam_step_leaves_what_it_does_not_cover_to_optimizer_step():
    net = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2, amsgrad=True)
    net(torch.ones(1, 3)).sum().backward()
    adam_step(opt)
    adam_step(opt)
    assert int(opt.state[net.weight]["step"]) == 2 and "max_exp_avg_sq" in opt.state[net.weight]


def test_checkpoints_of_the_fast_path_load_in_the_module_path():
    fast = state_sac(update_path="functional")
    run_updates(fast, batches(3))
    buffer = io.BytesIO()
    torch.save(fast.state_dict(), buffer)
    buffer.seek(0)
    plain = state_sac(seed=5)
    plain.load_state_dict(torch.load(buffer, weights_only=True))
    assert all(torch.equal(x, y) for x, y in zip(tensors(fast).values(), tensors(plain).values()))


@pytest.mark.parametrize(("kw", "words"), [
    ({"update_path": "fast"}, "agent.update_path='fast'"),
    ({"mlp_precision": "fp16"}, "agent.mlp_precision='fp16'"),
    ({"mlp_precision": "bf16"}, "applies to the functional update only"),
])
def test_bad_fast_path_settings_are_one_line(kw, words):
    with pytest.raises(ConfigError, match=words):
        SACConfig(**kw)


def test_the_fast_path_refuses_pixels_with_the_fix():
    obs = (6, 16, 16)
    encoder = make_conv(ConvConfig(depth=2, channels=8, feature_dim=16), obs)
    with pytest.raises(ConfigError, match=r"pixel observations.*set agent.update_path=modules"):
        SAC(SACConfig(update_path="functional"), encoder, obs, SPACE, torch.device("cpu"))


def test_a_state_preset_with_diagnostics_gets_the_whole_fix_in_one_line(tmp_path):
    """The state presets set update_path=compiled and mlp_precision=auto: the refusal names both keys, and
    the overrides it names build."""
    from visrep import config
    from visrep.train.builders import build_agent, build_env

    def agent(*extra):
        cfg = config.load("dmc/cartpole_swingup-state-sac", [f"runs_dir={tmp_path}", "agent.diagnostics=true",
                                                             "device=cpu", *extra])
        env = build_env(cfg, seed=1)
        return build_agent(cfg, env.observation_space, env.action_space, torch.device("cpu"))

    fix = r"agent.diagnostics: set agent.update_path=modules agent.mlp_precision=fp32$"
    with pytest.raises(ConfigError, match=fix):
        agent()
    assert agent("agent.update_path=modules", "agent.mlp_precision=fp32").cfg.diagnostics


def test_flush_denormal_is_set_per_run(tmp_path):
    from visrep import config
    from visrep.train.session import Session

    tiny = torch.tensor([1e-39])
    Session(config.load("debug", ["flush_denormal=true", f"runs_dir={tmp_path}"]), tmp_path / "a")
    flushed = (tiny * 1.0).item()
    Session(config.load("debug", [f"runs_dir={tmp_path}"]), tmp_path / "b")
    assert (tiny * 1.0).item() > 0
    if torch.set_flush_denormal(True):  # the CPU can flush: the first run did
        assert flushed == 0.0
    torch.set_flush_denormal(False)


def test_sac_state_bench_steady_window_and_budget_check():
    from visrep.bench import sac_state

    marks = [(1000, 0.0), (2000, 10.0), (3000, 14.0), (4000, 18.0)]
    assert sac_state._steady(marks, 2000) == pytest.approx(2000 / 8.0)
    assert np.isnan(sac_state._steady(marks[:2], 2000))
    with pytest.raises(ValueError, match="--steps 1500 must be at least"):
        sac_state.run(steps=1500, seed_steps=1000)
    # the per-episode median: 1000 / 4 s twice and 1000 / 10 s once -> 250 steps/s, whatever the slow one
    assert sac_state._median_episode(marks, 1000) == pytest.approx(250.0)
    assert np.isnan(sac_state._median_episode(marks[:1], 1000))
    with pytest.raises(ValueError, match="--rounds 0"):
        sac_state.run(steps=4000, seed_steps=1000, rounds=0)


def test_sac_state_bench_rounds_alternate_the_order_and_take_the_median_ratio(monkeypatch):
    from visrep.bench import sac_state

    calls, ours, theirs = [], iter([100.0, 80.0, 120.0]), iter([40.0, 40.0, 30.0])

    def fake(name, rates):
        def bench(*args, **kwargs):
            calls.append(name)
            rate = next(rates)
            return {"steps_per_s": rate, "steady_steps_per_s": rate, "median_episode_steps_per_s": rate}
        return bench

    monkeypatch.setattr(sac_state, "bench_visrep", fake("visrep", ours))
    monkeypatch.setattr(sac_state, "bench_sb3", fake("sb3", theirs))
    result = sac_state.run(steps=4000, seed_steps=1000, modules=False, rounds=3)
    assert calls == ["visrep", "sb3", "sb3", "visrep", "visrep", "sb3"]  # ABBA: a drifting load falls on both
    assert [r["ratio"] for r in result["rounds"]] == [2.5, 2.0, 4.0] and result["ratio"] == 2.5
