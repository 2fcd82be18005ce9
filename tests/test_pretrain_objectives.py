"""Pretraining math and modules: ELBO terms and InfoNCE by hand, VAE / InfoMax gradients, encoder
files, and a tiny end-to-end `pretrain` whose encoder loads frozen."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from visrep import config
from visrep.data.datasets import DatasetWriter
from visrep.encoders.conv6 import Conv6Config, make_conv6
from visrep.encoders.pretrained import (
    build_encoder,
    encoder_frozen,
    load_encoder_weights,
    save_encoder,
)
from visrep.objectives import functional as Fn
from visrep.objectives.stdim import InfoMaxConfig, make_infomax
from visrep.objectives.vae import VAEConfig, make_vae
from visrep.types import Batch


def test_gaussian_kl_by_hand():
    mu = torch.tensor([[1.0, 0.0]])
    logvar = torch.tensor([[0.0, math.log(2.0)]])
    # 0.5 (1 + 1 - 1 - 0) + 0.5 (0 + 2 - 1 - log 2)
    assert Fn.gaussian_kl(mu, logvar).item() == pytest.approx(0.5 + 0.5 * (1 - math.log(2)))


def test_reconstruction_terms_and_elbo_by_hand():
    logits, target = torch.zeros(2, 1, 2, 2), torch.full((2, 1, 2, 2), 0.5)
    torch.testing.assert_close(Fn.bernoulli_nll(logits, target), torch.full((2,), 4 * math.log(2)))
    mean = torch.ones(1, 3)
    assert Fn.gaussian_nll(mean, torch.zeros(1, 3)).item() == pytest.approx(1.5)
    nll, kl = torch.tensor([2.0, 4.0]), torch.tensor([1.0, 3.0])
    assert Fn.negative_elbo(nll, kl, beta=0.5).item() == pytest.approx((2.5 + 5.5) / 2)
    z = Fn.reparameterize(
        torch.tensor([[1.0]]), torch.tensor([[math.log(4.0)]]), noise=torch.tensor([[0.5]])
    )
    assert z.item() == pytest.approx(2.0)  # 1 + 2 * 0.5
    assert [Fn.linear_anneal(e, 10, 1.0) for e in (0, 5, 10, 20)] == [0.0, 0.5, 1.0, 1.0]


def _eq1(scores: torch.Tensor) -> float:
    """Eq. 1 of the decoupling study written out as loops."""
    k = scores.shape[0]
    total = 0.0
    for i in range(k):
        denominator = sum(math.exp(scores[i, j]) for j in range(k)) / k
        total += math.log(math.exp(scores[i, i]) / denominator)
    return -total / k


def test_info_nce_matches_eq1_and_bounds():
    a = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    scores = Fn.dot_scores(a, a)
    assert Fn.info_nce(scores, subtract_log_k=True).item() == pytest.approx(_eq1(scores))
    uninformative = Fn.info_nce(torch.zeros(4, 4), subtract_log_k=True).item()
    assert uninformative == pytest.approx(0.0)  # uninformative: MI bound 0
    assert Fn.info_nce(torch.eye(4) * 50, subtract_log_k=True).item() == pytest.approx(
        -math.log(4), abs=1e-6
    )  # bound log K


def test_global_local_and_local_local_average_over_locations():
    g, local_a, local_b = torch.randn(3, 2), torch.randn(3, 4, 2), torch.randn(3, 4, 2)
    gl = np.mean([_eq1(g @ local_b[:, l].T) for l in range(4)])
    ll = np.mean([_eq1(local_a[:, l] @ local_b[:, l].T) for l in range(4)])
    assert Fn.global_local_info_nce(g, local_b).item() == pytest.approx(gl, rel=1e-5)
    assert Fn.local_local_info_nce(local_a, local_b).item() == pytest.approx(ll, rel=1e-5)
    fmap = torch.arange(12.0).view(1, 3, 2, 2)
    assert Fn.flatten_locations(fmap)[0, 1].tolist() == [1.0, 5.0, 9.0]


def _batch(n=4):
    obs = torch.randint(0, 255, (n, 4, 96, 96), dtype=torch.uint8)
    nxt = torch.randint(0, 255, (n, 4, 96, 96), dtype=torch.uint8)
    return Batch(obs, torch.rand(n, 3), torch.zeros(n, 1), torch.ones(n, 1), nxt)


def test_vae_loss_trains_encoder_and_anneals_beta():
    encoder = make_conv6(Conv6Config(final_relu=False), (4, 96, 96))
    vae = make_vae(VAEConfig(beta_anneal_epochs=10), encoder, (4, 96, 96), (3,))
    vae.set_epoch(2.5)
    loss, metrics = vae.loss(encoder, _batch())
    loss.backward()
    assert metrics["vae/beta"] == pytest.approx(0.25) and math.isfinite(loss.item())
    assert encoder.trunk.layers[0][0].weight.grad.abs().sum() > 0
    assert vae.reconstruct(encoder, _batch().obs).shape == (4, 4, 96, 96)
    assert not any(p is q for p in vae.parameters() for q in encoder.parameters())  # heads only


@pytest.mark.parametrize("action_weight", [0.0, 1.0])
def test_infomax_losses_and_gradients(action_weight):
    encoder = make_conv6(Conv6Config(), (4, 96, 96))
    objective = make_infomax(InfoMaxConfig(action_weight=action_weight), encoder, (4, 96, 96), (3,))
    loss, metrics = objective.loss(encoder, _batch(8))
    loss.backward()
    assert ("infomax/action" in metrics) == (action_weight > 0) and math.isfinite(loss.item())
    assert encoder.trunk.layers[0][0].weight.grad.abs().sum() > 0


def test_encoder_file_round_trip_and_shape_check(tmp_path):
    cfg = Conv6Config()
    encoder = make_conv6(cfg, (4, 96, 96))
    path = save_encoder(
        tmp_path, encoder, {"name": "conv6", "channels": list(cfg.channels)}, (4, 96, 96)
    )
    other = make_conv6(cfg, (4, 96, 96))
    load_encoder_weights(other, path)
    for key, value in encoder.state_dict().items():
        torch.testing.assert_close(other.state_dict()[key], value)
    with pytest.raises(ValueError, match="trained on observations"):
        load_encoder_weights(make_conv6(cfg, (3, 96, 96)), tmp_path)


def test_pretrain_end_to_end_then_frozen_load(tmp_path):
    from visrep.train.pretrain import pretrain

    rng = np.random.default_rng(0)
    writer = DatasetWriter({"frame_skip": 2, "frame_stack": 4})
    for _ in range(2):
        writer.add_episode(
            rng.integers(0, 255, (14, 1, 96, 96), dtype=np.uint8),
            rng.random((14, 3)).astype(np.float32),
            np.zeros(14, np.float32),
        )
    data = writer.dataset().save(tmp_path / "d.npz")
    cfg = config.from_dict(
        {
            "encoder": {"name": "conv6", "final_relu": False},
            "objective": {"name": "vae"},
            "pretrain": {"dataset": str(data), "epochs": 1, "batch_size": 4, "spacing": 2},
            "progress": False,
            "tensorboard": False,
        }
    )
    summary = pretrain(cfg, tmp_path)
    assert (
        summary["spacing"] == 2 and summary["offset"] == 2 and summary["iterations"] == 3
    )  # 6 anchors per episode / batch 4
    assert (tmp_path / "loss.png").is_file() and (tmp_path / "reconstructions.png").is_file()
    frozen_cfg = config.from_dict(
        {
            "encoder": {
                "name": "conv6",
                "final_relu": False,
                "checkpoint": str(tmp_path),
                "freeze": True,
            }
        }
    ).encoder
    encoder = build_encoder(frozen_cfg, (4, 96, 96))
    assert encoder_frozen(encoder) and not encoder.training


def test_pretrain_resume_equals_an_uninterrupted_run(tmp_path):
    from visrep import checkpoint
    from visrep.log import read_csv
    from visrep.train.pretrain import pretrain

    torch.set_num_threads(1)
    rng = np.random.default_rng(1)
    writer = DatasetWriter({"frame_skip": 1, "frame_stack": 2})
    writer.add_episode(rng.integers(0, 255, (10, 1, 96, 96), dtype=np.uint8),
                       rng.random((10, 3)).astype(np.float32), np.zeros(10, np.float32))
    data = writer.dataset().save(tmp_path / "d.npz")

    def cfg(epochs):
        return config.from_dict({
            "encoder": {"name": "conv6", "channels": [4, 4, 4, 4, 4, 4], "final_relu": False},
            "objective": {"name": "vae", "beta_anneal_epochs": 3},
            "pretrain": {"dataset": str(data), "epochs": epochs, "batch_size": 4, "checkpoint_every_epochs": 1,
                         "figures": False},
            "progress": False, "tensorboard": False, "seed": 3})

    straight, parted = tmp_path / "straight", tmp_path / "parted"
    straight.mkdir(), parted.mkdir()
    pretrain(cfg(4), straight)
    pretrain(cfg(2), parted)  # "stopped" after 2 epochs ...
    assert checkpoint.latest(parted).name.endswith(f"{4:010d}.pt")  # 2 iterations per epoch
    summary = pretrain(cfg(4), parted, resume=True)  # ... and resumed to 4
    assert summary["iterations"] == 8
    a = torch.load(checkpoint.latest(straight), weights_only=True)["agent"]["encoder"]
    b = torch.load(checkpoint.latest(parted), weights_only=True)["agent"]["encoder"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    strip = [{k: v for k, v in r.items() if k != "seconds"} for r in read_csv(straight / "train.csv")]
    assert strip == [{k: v for k, v in r.items() if k != "seconds"} for r in read_csv(parted / "train.csv")]


def test_info_nce_forms_differ_by_log_k_only():
    scores = torch.randn(2, 3, 3, generator=torch.Generator().manual_seed(0))
    plain = Fn.info_nce(scores, subtract_log_k=False)  # CURL's form: the cross-entropy
    rows = torch.nn.functional.cross_entropy(scores.reshape(6, 3), torch.tensor([0, 1, 2, 0, 1, 2]))
    assert plain.item() == pytest.approx(rows.item(), rel=1e-6)
    assert (plain - Fn.info_nce(scores, subtract_log_k=True)).item() == pytest.approx(math.log(3), rel=1e-6)


def test_schedule_factor_warmup_then_cosine_by_hand():
    from visrep.optim import schedule_factor

    cosine = [schedule_factor(step, 10, 2, "cosine") for step in range(10)]
    assert cosine[:2] == [0.5, 1.0]  # (step + 1) / warmup
    assert cosine[2] == 1.0 and cosine[6] == pytest.approx(0.5)  # half-way through the 8 cosine steps
    assert cosine[9] == pytest.approx(0.5 * (1 + math.cos(math.pi * 7 / 8)))
    assert [schedule_factor(s, 10, 2, "constant") for s in (0, 1, 5)] == [0.5, 1.0, 1.0]


def test_adam_adds_weight_decay_to_the_gradient_adamw_decouples_it():
    from visrep.optim import make_optimizer

    def one_step(name: str) -> float:
        weight = torch.ones(1, requires_grad=True)
        opt = make_optimizer(name, [weight], lr=0.1, weight_decay=0.5)
        weight.grad = torch.zeros(1)
        opt.step()
        return weight.item()

    assert one_step("adamw") == pytest.approx(1 - 0.1 * 0.5)  # w <- w (1 - lr wd), a zero Adam step
    assert one_step("adam") == pytest.approx(1 - 0.1, rel=1e-6)  # gradient wd * w: Adam's first step is lr


def test_unknown_optimizer_or_schedule_is_refused_in_one_line():
    from visrep.optim import make_optimizer, make_schedule

    with pytest.raises(config.ConfigError, match="choose one of: adam, adamw") as err:
        config.from_dict({"pretrain": {"optimizer": "sgd"}})
    assert "\n" not in str(err.value)
    with pytest.raises(config.ConfigError, match="constant, cosine"):
        config.from_dict({"pretrain": {"schedule": "linear"}})
    with pytest.raises(config.ConfigError, match=r"unknown optimizer 'adamv' \(did you mean 'adam"):
        make_optimizer("adamv", [torch.zeros(1, requires_grad=True)], 1e-3)
    with pytest.raises(config.ConfigError, match="unknown schedule 'cosin'"):
        make_schedule(torch.optim.Adam([torch.zeros(1, requires_grad=True)]), "cosin", 10)


class _Scaled(torch.nn.Module):
    """A test objective: loss = scale * sum(encoder(obs)) (scale NaN: a diverged loss)."""

    def __init__(self, scale: float):
        super().__init__()
        self.scale, self.updates = scale, 0

    def loss(self, encoder, batch, z=None):
        z = encoder(batch.obs.float()) if z is None else z
        loss = self.scale * z.sum()
        return loss, {"scaled/loss": loss.item()}

    def after_update(self, encoder):
        self.updates += 1


def test_objective_step_guards_before_backward_and_clips():
    from visrep.errors import NonFiniteLoss
    from visrep.objectives.step import objective_step

    batch = Batch(torch.ones(2, 3), torch.zeros(2, 1), torch.zeros(2, 1), torch.ones(2, 1), torch.ones(2, 3))
    encoder = torch.nn.Linear(3, 2)
    before = [p.detach().clone() for p in encoder.parameters()]
    opt = torch.optim.SGD(encoder.parameters(), lr=1.0)
    nan = _Scaled(float("nan"))
    with pytest.raises(NonFiniteLoss, match="pretrain/loss = nan at iteration 3"):
        objective_step(nan, encoder, batch, [opt, None], name="pretrain/loss", where="iteration 3")
    assert all(p.grad is None for p in encoder.parameters()) and nan.updates == 0  # no backward, no step
    assert all(torch.equal(a, b) for a, b in zip(before, encoder.parameters()))
    objective = _Scaled(10.0)
    metrics = objective_step(objective, encoder, batch, [opt], grad_clip=1.0)
    grads = torch.cat([p.grad.flatten() for p in encoder.parameters()])
    assert grads.norm().item() == pytest.approx(1.0, rel=1e-5)  # clipped from 10 * sqrt(2 * (4 + 1) + ...)
    assert metrics["loss"] == pytest.approx(metrics["scaled/loss"]) and objective.updates == 1
    moved = torch.cat([(b - p).flatten() for b, p in zip(before, encoder.parameters())])
    torch.testing.assert_close(moved, grads)  # SGD lr 1 took the clipped gradient
    critic = (encoder.weight**2).sum()  # the joint form: a caller's loss plus the weighted objective's
    metrics = objective_step(objective, encoder, batch, [opt], extra_loss=critic, weight=0.5)
    assert metrics["loss"] == pytest.approx(critic.item() + 0.5 * metrics["scaled/loss"], rel=1e-6)


def test_objective_step_is_the_one_guarded_step_and_trains_only_its_optimizers(monkeypatch):
    from visrep import step as step_module
    from visrep.objectives import step as objective_step_module

    calls = []
    real = step_module.guarded_step
    monkeypatch.setattr(objective_step_module, "guarded_step",
                        lambda *a, **k: calls.append(k.get("clip")) or real(*a, **k))
    batch = Batch(torch.ones(2, 3), torch.zeros(2, 1), torch.zeros(2, 1), torch.ones(2, 1), torch.ones(2, 3))
    encoder, bystander = torch.nn.Linear(3, 2), torch.nn.Linear(2, 1)
    opt = torch.optim.SGD(encoder.parameters(), lr=0.1)
    extra = bystander(encoder(batch.obs)).sum()  # a caller's loss that also reaches a module nobody steps
    objective_step_module.objective_step(_Scaled(1.0), encoder, batch, [opt], extra_loss=extra,
                                         clip_per_optimizer=True, grad_clip=1.0)
    assert calls == ["each"]  # through visrep/step.guarded_step, SAC's per-optimizer clipping passed on
    assert all(p.grad is not None for p in encoder.parameters())
    assert all(p.grad is None for p in bystander.parameters())  # backward on the optimizers' own params


def test_pretrain_cosine_adamw_resume_equals_an_uninterrupted_run(tmp_path):
    import shutil

    from visrep import checkpoint
    from visrep.log import read_csv
    from visrep.train.pretrain import pretrain

    cfg = _tiny_vae(_one_episode(tmp_path, seed=2), 3, {"beta_anneal_epochs": 3}, optimizer="adamw",
                    weight_decay=0.05, schedule="cosine", warmup_epochs=1, lr=1e-3)
    straight = tmp_path / "straight"
    straight.mkdir()
    pretrain(cfg, straight)  # 8 iterations, checkpoints at 4 and 8
    parted = tmp_path / "parted"
    shutil.copytree(straight, parted)
    checkpoint.latest(parted).unlink()  # as if stopped at iteration 4 of the same 8
    middle = torch.load(checkpoint.latest(parted), weights_only=True)
    assert [s["last_epoch"] for s in middle["schedules"]] == [4, 4]  # the schedules' state is saved
    assert pretrain(cfg, parted, resume=True)["iterations"] == 8
    a = torch.load(checkpoint.latest(straight), weights_only=True)["agent"]
    b = torch.load(checkpoint.latest(parted), weights_only=True)["agent"]
    assert all(torch.equal(a["encoder"][k], b["encoder"][k]) for k in a["encoder"])
    # warm-up 2 iterations, then cosine over 6: at 4 the factor is 0.5 (1 + cos(pi / 3)) = 0.75
    assert middle["agent"]["optimizers"][0]["param_groups"][0]["lr"] == pytest.approx(7.5e-4)
    assert b["optimizers"][0]["param_groups"][0]["lr"] == a["optimizers"][0]["param_groups"][0]["lr"]
    assert a["optimizers"][0]["param_groups"][0]["weight_decay"] == 0.05
    strip = [{k: v for k, v in r.items() if k != "seconds"} for r in read_csv(straight / "train.csv")]
    assert strip == [{k: v for k, v in r.items() if k != "seconds"} for r in read_csv(parted / "train.csv")]


def test_a_pretrain_checkpoint_of_the_layout_before_session_still_resumes(tmp_path):
    # before pretraining ran on train.session.Session its checkpoints held encoder / objective /
    # optimizers at the top level, counters in iterations and both RNG states under "rng"
    import shutil

    from visrep import checkpoint
    from visrep.log import read_csv
    from visrep.train.pretrain import pretrain

    cfg = _tiny_vae(_one_episode(tmp_path, seed=4), 5)
    straight, parted = tmp_path / "straight", tmp_path / "parted"
    straight.mkdir()
    pretrain(cfg, straight)
    shutil.copytree(straight, parted)
    checkpoint.latest(parted).unlink()
    path = checkpoint.latest(parted)
    new = torch.load(path, weights_only=True)
    old = {**new["agent"], "schedules": new["schedules"], "row": new["row"], "sums": new["sums"],
           "counters": {"iteration": new["counters"]["frame"], "seconds": new["counters"]["seconds"]},
           "rng": {"numpy": new["numpy_rng"], "global": new["rng"]}, "log_rows": new["log_rows"]}
    torch.save(old, path)
    assert pretrain(cfg, parted, resume=True)["iterations"] == 8
    a, b = (torch.load(checkpoint.latest(d), weights_only=True)["agent"]["encoder"] for d in (straight, parted))
    assert all(torch.equal(a[k], b[k]) for k in a)
    strip = [[{k: v for k, v in r.items() if k != "seconds"} for r in read_csv(d / "train.csv")]
             for d in (straight, parted)]
    assert strip[0] == strip[1]


def _one_episode(tmp_path, seed: int):
    """A 10-frame single-episode dataset of 96 x 96 noise (frame skip 1, stack 2); one torch thread."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(seed)
    writer = DatasetWriter({"frame_skip": 1, "frame_stack": 2})
    writer.add_episode(rng.integers(0, 255, (10, 1, 96, 96), dtype=np.uint8),
                       rng.random((10, 3)).astype(np.float32), np.zeros(10, np.float32))
    return writer.dataset().save(tmp_path / "d.npz")


def _tiny_vae(data, seed: int, objective: dict | None = None, **pretrain):
    """A 4-channel conv6 VAE pretraining config: 4 epochs of batch 4, checkpoints every 2 epochs."""
    return config.from_dict({
        "encoder": {"name": "conv6", "channels": [4, 4, 4, 4, 4, 4], "final_relu": False},
        "objective": {"name": "vae", **(objective or {})},
        "pretrain": {"dataset": str(data), "epochs": 4, "batch_size": 4, "checkpoint_every_epochs": 2,
                     "figures": False, **pretrain},
        "progress": False, "tensorboard": False, "seed": seed})


def test_pretrain_log_every_rows_are_the_means_of_their_steps_and_resume_between_rows(tmp_path):
    # 2 iterations an epoch, 4 epochs: rows at 3, 6 and 8 (the last averages 2 steps); the checkpoints at
    # iterations 4 and 8 fall between rows, so the one at 4 carries a partial sum across a resume
    import shutil

    from visrep import checkpoint
    from visrep.log import read_csv
    from visrep.train.pretrain import pretrain

    data = _one_episode(tmp_path, seed=5)
    per_step, every3 = tmp_path / "per_step", tmp_path / "every3"
    per_step.mkdir(), every3.mkdir()
    finals = [pretrain(_tiny_vae(data, 6, log_every=n), d)["final"] for n, d in ((1, per_step), (3, every3))]
    steps, rows = read_csv(per_step / "train.csv"), read_csv(every3 / "train.csv")
    assert [int(r["frame"]) for r in steps] == list(range(1, 9))
    assert [int(r["frame"]) for r in rows] == [3, 6, 8]
    assert [float(r["epoch"]) for r in rows] == [1.5, 3.0, 4.0]
    for row, group in zip(rows, ([0, 1, 2], [3, 4, 5], [6, 7])):
        for key in ("pretrain/loss", "vae/kl", "vae/mse"):
            assert float(row[key]) == pytest.approx(np.mean([float(steps[i][key]) for i in group]), rel=1e-5)
    for final in finals:  # the last epoch's mean (iterations 7-8), whatever the row cadence
        assert final["pretrain/loss"] == pytest.approx(np.mean([float(steps[i]["pretrain/loss"]) for i in (6, 7)]),
                                                       rel=1e-5)
    parted = tmp_path / "parted"
    shutil.copytree(every3, parted)
    checkpoint.latest(parted).unlink()  # as if stopped at iteration 4, one step past the row at 3
    assert pretrain(_tiny_vae(data, 6, log_every=3), parted, resume=True)["iterations"] == 8
    strip = [[{k: v for k, v in r.items() if k != "seconds"} for r in read_csv(d / "train.csv")]
             for d in (every3, parted)]
    assert strip[0] == strip[1]
    with pytest.raises(ValueError, match="pretrain.log_every=-1"):
        _tiny_vae(data, 6, log_every=-1)
