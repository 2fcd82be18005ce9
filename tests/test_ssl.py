"""Self-supervised objectives (docs/methods/ssl.md): NT-Xent, BYOL and VICReg against hand-computed
values on tiny batches, BYOL's gradient isolation and EMA target, gradient into the encoder, VINN's
views, and `visrep pretrain` end to end on a fake-env expert dataset (plus a bit-exact BYOL resume)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from visrep import config
from visrep.encoders.resnet import ResNetConfig, make_resnet
from visrep.objectives import ssl_functional as S
from visrep.objectives.byol import BYOLConfig, make_byol
from visrep.objectives.simclr import SimCLRConfig, make_simclr
from visrep.objectives.step import objective_step
from visrep.objectives.vicreg import VICRegConfig, make_vicreg
from visrep.types import Batch

OBS_SHAPE = (3, 16, 16)


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny BatchNorm ResNets: torch's OpenMP threads only wait on each other on a shared 2-core VM."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _batch(n: int = 6, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 256, (n, *OBS_SHAPE), dtype=torch.uint8, generator=g)
    return Batch(obs=obs, action=torch.zeros(n, 1), reward=torch.zeros(n, 1), discount=torch.ones(n, 1),
                 next_obs=obs)


def _encoder():
    torch.manual_seed(0)
    return make_resnet(ResNetConfig(width=4, feature_dim=0), OBS_SHAPE)


MAKERS = {
    "byol": lambda e: make_byol(BYOLConfig(hidden_dim=16, projection_dim=8), e, OBS_SHAPE, (1,)),
    "simclr": lambda e: make_simclr(SimCLRConfig(hidden_dim=16, projection_dim=8), e, OBS_SHAPE, (1,)),
    "vicreg": lambda e: make_vicreg(VICRegConfig(hidden_dim=16, projection_dim=8), e, OBS_SHAPE, (1,)),
}


# ---------------------------------------------------------------- NT-Xent
def _nt_xent_loops(z_a: torch.Tensor, z_b: torch.Tensor, t: float) -> float:
    """SimCLR's l(i, j) written out: each of the 2N anchors against the 2N - 1 others."""
    u = [v / v.norm() for v in torch.cat([z_a, z_b])]
    n2 = len(u)
    total = 0.0
    for i in range(n2):
        positive = (i + n2 // 2) % n2
        denominator = sum(math.exp(float(u[i] @ u[k]) / t) for k in range(n2) if k != i)
        total += -math.log(math.exp(float(u[i] @ u[positive]) / t) / denominator)
    return total / n2


def test_nt_xent_by_hand():
    basis = torch.eye(2)
    # u = e1, e2, e1, e2: each anchor has its positive at cos 1, the others at cos 0 (one of them itself
    # excluded): -log(e^(1/T) / (e^(1/T) + 2)) = log(1 + 2 e^(-1/T)), T = 0.5
    assert S.nt_xent(basis, basis, 0.5).item() == pytest.approx(math.log(1 + 2 * math.exp(-2.0)))
    z_a = torch.tensor([[1.0, 0.0], [0.0, 3.0], [1.0, 1.0]])
    z_b = torch.tensor([[0.6, 0.8], [0.0, 2.0], [-1.0, 0.5]])
    for t in (0.5, 0.1):
        assert S.nt_xent(z_a, z_b, t).item() == pytest.approx(_nt_xent_loops(z_a, z_b, t), rel=1e-5)
    scores = S.nt_xent_scores(z_a, z_b, 0.5)  # positives on the diagonal, each anchor's self at -inf
    cosines = [0.6, 1.0, -0.5 / math.sqrt(2.5)]  # cos(z_a_i, z_b_i), the same from either side
    assert scores.diagonal().tolist() == pytest.approx([c / 0.5 for c in cosines * 2], rel=1e-5)
    assert torch.isinf(scores).sum().item() == 6 and (scores[torch.arange(6), (torch.arange(6) + 3) % 6] < 0).all()


# ---------------------------------------------------------------- BYOL
def test_byol_loss_by_hand_is_symmetric_and_scale_free():
    p = torch.tensor([[[1.0, 0.0]], [[0.0, 1.0]]])  # (2, B=1, D=2): predictions of views a and b
    target = torch.tensor([[[1.0, 0.0]], [[1.0, 1.0]]])  # target projections of views a and b
    # p_a against z'_b: 2 - 2 / sqrt(2); p_b against z'_a: 2 - 0
    assert S.byol_loss(p, target).item() == pytest.approx(4.0 - math.sqrt(2.0))
    assert S.byol_loss(3.0 * p, 0.5 * target).item() == pytest.approx(4.0 - math.sqrt(2.0))
    two = torch.cat([p, -p], dim=1)  # a second sample: opposite predictions, mean over B
    assert S.byol_loss(two, torch.cat([target, target], dim=1)).item() == pytest.approx(4.0)


def test_byol_target_moves_only_by_ema_and_predictor_is_online_only():
    encoder = _encoder()
    byol = MAKERS["byol"](encoder)
    assert BYOLConfig(momentum=0.99).tau == pytest.approx(0.01)  # the target keeps 99 %
    calls = {"predictor": 0, "target_grad": []}
    byol.predictor.register_forward_hook(lambda *_: calls.__setitem__("predictor", calls["predictor"] + 1))
    byol.target_encoder.register_forward_hook(lambda *_: calls["target_grad"].append(torch.is_grad_enabled()))
    before = {k: v.clone() for k, v in byol.target_encoder.state_dict().items()}
    optimizers = [torch.optim.Adam(encoder.parameters(), lr=1e-2), byol.make_optimizer()]
    objective_step(byol, encoder, _batch(), optimizers)
    assert calls["predictor"] == 2 and calls["target_grad"] == [False, False]  # online side only; no grad
    assert all(p.grad is None for p in byol.target_encoder.parameters())
    assert all(p.grad is None for p in byol.target_projector.parameters())
    params = dict(byol.target_encoder.named_parameters())
    online = dict(encoder.named_parameters())
    moved = 0
    for name, target in params.items():  # target = 0.99 old + 0.01 online (after the step)
        expected = torch.lerp(before[name], online[name].detach(), 0.01)
        torch.testing.assert_close(target, expected, rtol=0, atol=1e-6)
        moved += int(not torch.equal(target, before[name]))
    assert moved > 0
    assert not any(p in {id(q) for q in byol.target_encoder.parameters()}
                   for g in optimizers[1].param_groups for p in map(id, g["params"]))


def test_byol_joint_pass_is_one_pass_of_2b_images_with_the_same_loss_where_batchnorm_is_frozen():
    """objective.joint_pass: each network sees both views stacked once (byol-pytorch's forward); with
    BatchNorm on running statistics (eval) that is the per-view loss exactly, in training BatchNorm's
    statistics span both views and the loss moves; the gradient still reaches the encoder only online."""
    def build(joint):
        encoder = _encoder()
        torch.manual_seed(1)
        return encoder, make_byol(BYOLConfig(hidden_dim=16, projection_dim=8, joint_pass=joint), encoder,
                                  OBS_SHAPE, (1,))

    (enc_a, split), (enc_b, joint) = build(False), build(True)
    sizes = []
    joint.target_encoder.register_forward_hook(lambda m, args, out: sizes.append(args[0].shape[0]))
    losses = {}
    for train in (False, True):
        for name, enc, byol in (("split", enc_a, split), ("joint", enc_b, joint)):
            enc.train(train), byol.train(train)
            torch.manual_seed(7)  # the same view draws
            losses[name, train] = byol.loss(enc, _batch())[0]
    assert sizes == [12, 12]  # one target pass over 2 x 6 images per call
    torch.testing.assert_close(losses["joint", False], losses["split", False], rtol=1e-5, atol=1e-6)
    assert abs(losses["joint", True].item() - losses["split", True].item()) > 1e-4
    losses["joint", True].backward()
    assert all(p.grad is not None for p in enc_b.parameters())
    assert all(p.grad is None for p in joint.target_encoder.parameters())


# ---------------------------------------------------------------- VICReg
def test_vicreg_terms_by_hand_covariance_off_diagonal_and_variance_hinge():
    z_a = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]])  # mean 0, unbiased var 1, cov_01 = 0.5
    z_b = 0.5 * z_a  # var 0.25, cov_01 = 0.125
    invariance, variance, covariance = S.vicreg_terms(z_a, z_b)
    assert invariance.item() == pytest.approx(4 * 0.25 / 6)  # mean over all N x D entries
    # hinge at 1: z_a (std sqrt(1 + eps) > 1) adds 0, z_b 1 - sqrt(0.25 + eps) per dim
    assert variance.item() == pytest.approx(1.0 - math.sqrt(0.25 + 1e-4))
    # (1/D) sum_{i != j} cov_ij^2: 2 * 0.5^2 / 2 + 2 * 0.125^2 / 2 (the diagonal variances excluded)
    assert covariance.item() == pytest.approx(0.25 + 0.015625)
    assert S.vicreg_covariance(torch.tensor([[1.0, 0.0], [-1.0, 0.0]])).item() == 0.0  # only a variance
    # eps inside the square root: a constant dimension costs 1 - sqrt(eps) = 0.99, not 1
    assert S.vicreg_variance(torch.zeros(4, 3)).item() == pytest.approx(0.99)
    assert S.vicreg_variance(3.0 * z_a).item() == 0.0  # above the hinge: zero, never negative


def test_vicreg_loss_weights_its_logged_terms_25_25_1():
    encoder = _encoder()
    vicreg = MAKERS["vicreg"](encoder)
    c = vicreg.cfg
    assert (c.invariance_weight, c.variance_weight, c.covariance_weight) == (25.0, 25.0, 1.0)
    loss, m = vicreg.loss(encoder, _batch())
    expected = 25 * m["vicreg/invariance"] + 25 * m["vicreg/variance"] + m["vicreg/covariance"]
    assert loss.item() == pytest.approx(expected, rel=1e-5) and m["vicreg/loss"] == pytest.approx(loss.item())


# ---------------------------------------------------------------- all three
@pytest.mark.parametrize("name", sorted(MAKERS))
def test_gradient_reaches_the_encoder_and_metrics_are_namespaced(name):
    encoder = _encoder()
    objective = MAKERS[name](encoder)
    loss, metrics = objective.loss(encoder, _batch())
    loss.backward()
    assert all(k.startswith(f"{name}/") for k in metrics) and np.isfinite(list(metrics.values())).all()
    grads = [p.grad for p in encoder.parameters()]
    assert all(g is not None for g in grads) and sum(g.abs().sum().item() for g in grads) > 0
    own = {id(p) for g in objective.make_optimizer().param_groups for p in g["params"]}
    assert own and not own & {id(p) for p in encoder.parameters()}  # heads only, never the encoder


def test_vinn_view_is_vinns_pipeline():
    from visrep import views

    pipeline = views.vinn_view(16)
    assert [(s.name, s.p) for s in pipeline.steps] == [("inception_crop", 1.0), ("color_jitter", 0.3),
                                                      ("grayscale", 0.2), ("gaussian_blur", 0.2)]
    assert pipeline.steps[0].options["scale"] == (0.6, 1.0)
    assert dict(pipeline.steps[1].options) == {"brightness": 0.8, "contrast": 0.8, "saturation": 0.8, "hue": 0.2}
    assert dict(pipeline.steps[3].options) == {"sigma": (1.0, 2.0), "kernel_size": 3}
    out = pipeline(_batch(4).obs, torch.Generator().manual_seed(0))
    assert out.shape == (4, *OBS_SHAPE) and out.dtype == torch.float32
    assert 0.0 <= out.min() and out.max() <= 255.0


# ---------------------------------------------------------------- visrep pretrain end to end
@pytest.fixture(scope="module")
def fake_demos(tmp_path_factory):
    """A Minari expert dataset (card.json) of 3 fake-env episodes: 16x16 renders, random actions."""
    from visrep.data.minari_io import EpisodeRecord, save_demos
    from visrep.envs.fake import FakeConfig, make_fake

    env, rng = make_fake(FakeConfig(size=16, episode_steps=12), seed=0), np.random.default_rng(0)
    episodes = []
    for i in range(3):
        env.reset(seed=i)
        frames, actions = [env.render().transpose(2, 0, 1)], []
        done = False
        while not done:
            actions.append(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            _, _, terminated, truncated, _ = env.step(actions[-1])
            frames.append(env.render().transpose(2, 0, 1))
            done = terminated or truncated
        t = len(actions)
        episodes.append(EpisodeRecord(np.stack(frames), rng.normal(size=(t + 1, 4)).astype(np.float32),
                                      np.stack(actions), np.zeros(t, np.float32), np.zeros(t, bool),
                                      np.r_[np.zeros(t - 1, bool), True], seed=i))
    env.close()
    folder = tmp_path_factory.mktemp("fake") / "demos"
    save_demos(folder, episodes, "fake", {"env": {"name": "fake", "frame_stack": 1}})
    return folder


@pytest.mark.parametrize("name", ["byol", "simclr", "vicreg"])
def test_visrep_pretrain_on_expert_demos(fake_demos, tmp_path, name):
    from visrep.cli import main
    from visrep.encoders.pretrained import build_encoder, encoder_frozen
    from visrep.log import read_csv

    overrides = [f"pretrain.dataset={fake_demos}", f"runs_dir={tmp_path}", "seed=0"]
    assert main(["pretrain", f"imitation/pretrain-{name}-fake-debug", *overrides]) == 0
    run_dir = (tmp_path / f"imitation-fake-pretrain-{name}-debug" / "latest").resolve()
    rows = read_csv(run_dir / "train.csv")
    # 3 episodes x 12 single frames (the card's frame stack 1) = 36 anchors -> 4 batches of 8 per epoch
    assert len(rows) == 2 and rows[-1]["frame"] == "8"
    terms = {"byol": ["byol/loss"], "simclr": ["simclr/loss", "simclr/accuracy"],
             "vicreg": ["vicreg/invariance", "vicreg/variance", "vicreg/covariance"]}[name]
    assert all(np.isfinite(float(r[k])) for r in rows for k in terms)  # what Figures 7-8 plot
    from visrep.analysis.ssl_curves import ssl_loss_figures

    figure = "ssl_vicreg_terms.png" if name == "vicreg" else "ssl_byol_simclr.png"
    assert [p.name for p in ssl_loss_figures([run_dir], tmp_path / "figures")] == [figure]
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "report")]) == 0  # Figs. 7-8 from visrep report
    assert (tmp_path / "report" / figure).stat().st_size > 0
    cfg = config.from_dict({"encoder": {"name": "resnet", "width": 4, "feature_dim": 0,
                                        "checkpoint": str(run_dir), "freeze": True}}).encoder
    encoder = build_encoder(cfg, (3, 16, 16))
    assert encoder_frozen(encoder) and encoder.repr_dim == 32


def test_byol_pretrain_resume_is_bit_exact_with_its_target(fake_demos, tmp_path):
    from visrep import checkpoint
    from visrep.log import read_csv
    from visrep.train.pretrain import pretrain

    def cfg(epochs):
        return config.load("imitation/pretrain-byol-fake-debug",
                           [f"pretrain.dataset={fake_demos}", f"pretrain.epochs={epochs}", "seed=5"])

    straight, parted = tmp_path / "straight", tmp_path / "parted"
    straight.mkdir(), parted.mkdir()
    pretrain(cfg(4), straight)
    pretrain(cfg(2), parted)
    assert pretrain(cfg(4), parted, resume=True)["iterations"] == 16
    a = torch.load(checkpoint.latest(straight), weights_only=True)["agent"]  # Session's layout
    b = torch.load(checkpoint.latest(parted), weights_only=True)["agent"]
    target_keys = [k for k in a["objective"] if k.startswith("target_encoder.")]
    assert target_keys  # the EMA target is part of the saved state
    for part in ("encoder", "objective"):
        assert all(torch.equal(a[part][k], b[part][k]) for k in a[part]), part
    strip = [{k: v for k, v in r.items() if k != "seconds"} for r in read_csv(straight / "train.csv")]
    assert strip == [{k: v for k, v in r.items() if k != "seconds"} for r in read_csv(parted / "train.csv")]
