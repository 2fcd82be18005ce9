"""SAC+AE's regularised autoencoder (docs/methods/sac_ae.md): loss terms by hand, decoder shape,
decoder-only weight decay, gradient flow inside a SAC update."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from joint_helpers import OBS_SHAPE, clone_params, same_params, tiny_agent, tiny_batch, tiny_encoder
from visrep.objectives.autoencoder import RAEConfig, make_rae, start_size
from visrep.objectives.joint_functional import latest_frame, rae_loss_terms, rae_target

pytestmark = pytest.mark.usefixtures("one_thread")


def test_target_preprocessing_by_hand():
    obs = torch.tensor([0, 7, 8, 128, 255], dtype=torch.uint8).view(1, 5, 1, 1)
    exact = rae_target(obs, bits=8, noise=False).flatten()
    assert torch.allclose(exact, torch.tensor([0, 7, 8, 128, 255]) / 256 - 0.5)
    five = rae_target(obs, bits=5, noise=False).flatten()  # floor(x / 8) / 32 - 0.5
    assert torch.allclose(five, torch.tensor([0, 0, 1, 16, 31]) / 32 - 0.5)
    noisy = rae_target(obs.expand(1000, 5, 1, 1), bits=5, noise=True) - five.view(1, 5, 1, 1)
    assert noisy.min() >= 0 and noisy.max() < 1 / 32 and noisy.std() > 0.005  # one bin of noise


def test_loss_terms_by_hand():
    reconstruction = torch.tensor([[[[1.0, 2.0]]], [[[0.0, -1.0]]]])  # (2, 1, 1, 2)
    target = torch.tensor([[[[0.0, 2.0]]], [[[1.0, 1.0]]]])
    z = torch.tensor([[1.0, 2.0], [3.0, 0.0]])
    recon, latent = rae_loss_terms(reconstruction, target, z)
    assert recon.item() == pytest.approx((1 + 0 + 1 + 4) / 4)
    assert latent.item() == pytest.approx((0.5 * 5 + 0.5 * 9) / 2)


def test_rae_loss_is_recon_plus_lambda_latent():
    encoder = tiny_encoder()
    cfg = RAEConfig(target_noise=False, latent_lambda=0.1)
    rae = make_rae(cfg, encoder, OBS_SHAPE, (2,))
    batch = tiny_batch()
    z = encoder(batch.obs)
    loss, metrics = rae.loss(encoder, batch, z=z)
    target = rae_target(batch.obs[:, -3:], bits=5, noise=False)
    recon = ((rae.decoder(z) - target) ** 2).mean()
    latent = (0.5 * (z**2).sum(1)).mean()
    assert loss.item() == pytest.approx((recon + 0.1 * latent).item(), rel=1e-5)
    assert metrics["rae/recon"] == pytest.approx(recon.item(), rel=1e-5)


@pytest.mark.parametrize("size", [16, 32, 84, 85])
def test_decoder_reaches_the_image_size(size):
    encoder = tiny_encoder((9, size, size))
    latest = make_rae(RAEConfig(), encoder, (9, size, size), (2,))
    stack = make_rae(RAEConfig(target="stack"), encoder, (9, size, size), (2,))
    z = torch.zeros(2, encoder.repr_dim)
    assert latest.decoder(z).shape == (2, 3, size, size)
    assert stack.decoder(z).shape == (2, 9, size, size)
    assert start_size(84, 4, 3) == (35, 1)  # SAC-AE: 32 x 35 x 35 before the deconvs


def test_decoder_architecture_follows_the_appendix():
    rae = make_rae(RAEConfig(), tiny_encoder(), OBS_SHAPE, (2,))
    linears = [m for m in rae.decoder.modules() if isinstance(m, nn.Linear)]
    deconvs = [m for m in rae.decoder.modules() if isinstance(m, nn.ConvTranspose2d)]
    assert len(linears) == 1 and len(deconvs) == 4
    assert [d.stride for d in deconvs] == [(1, 1)] * 3 + [(2, 2)]
    assert all(d.kernel_size == (3, 3) for d in deconvs)
    assert [d.out_channels for d in deconvs] == [32, 32, 32, 3]


def test_decoder_deconvs_are_delta_orthogonal():
    """SAC-AE ``weight_init`` on deconvs (encoders.base.delta_orthogonal_init_, the one copy): every tap
    but the centre is zero, the centre (in, out) slice is orthogonal with the ReLU gain, biases zero."""
    rae = make_rae(RAEConfig(), tiny_encoder(), OBS_SHAPE, (2,))
    deconvs = [m for m in rae.decoder.modules() if isinstance(m, nn.ConvTranspose2d)]
    gain = nn.init.calculate_gain("relu")
    for deconv in deconvs:
        weight = deconv.weight.detach().clone()
        centre = weight[:, :, 1, 1].clone()
        weight[:, :, 1, 1] = 0
        assert weight.abs().sum() == 0 and deconv.bias.abs().sum() == 0
        rows, cols = centre.shape
        gram = centre @ centre.T if rows <= cols else centre.T @ centre
        torch.testing.assert_close(gram, gain**2 * torch.eye(min(rows, cols)), atol=1e-5, rtol=0)


def test_latest_frame_is_the_last_channels():
    obs = torch.arange(9).view(1, 9, 1, 1)
    assert latest_frame(obs, 3).flatten().tolist() == [6, 7, 8]


def test_weight_decay_on_the_decoder_only():
    encoder = tiny_encoder()
    rae = make_rae(RAEConfig(weight_decay=1e-3), encoder, OBS_SHAPE, (2,))
    opt = rae.make_optimizer()
    assert len(opt.param_groups) == 1 and opt.param_groups[0]["weight_decay"] == 1e-3
    in_opt = {id(p) for g in opt.param_groups for p in g["params"]}
    assert in_opt == {id(p) for p in rae.decoder.parameters()}
    assert not in_opt & {id(p) for p in encoder.parameters()}
    # a zero loss: only weight decay can move anything, and it must move the decoder alone
    encoder_opt = torch.optim.Adam(encoder.parameters(), lr=1e-3)
    enc_before, dec_before = clone_params(encoder), clone_params(rae.decoder)
    loss, _ = rae.loss(encoder, tiny_batch())
    encoder_opt.zero_grad()
    opt.zero_grad()
    (0.0 * loss).backward()
    encoder_opt.step()
    opt.step()
    assert same_params(encoder, enc_before)
    assert not same_params(rae.decoder, dec_before)


def test_sac_critic_optimizer_has_no_weight_decay_and_owns_the_encoder():
    agent = tiny_agent(lambda enc: make_rae(RAEConfig(), enc, OBS_SHAPE, (2,)))
    critic_ids = {id(p) for g in agent.critic_opt.param_groups for p in g["params"]}
    assert {id(p) for p in agent.encoder.parameters()} <= critic_ids
    assert all(g["weight_decay"] == 0 for g in agent.critic_opt.param_groups)
    objective_ids = {id(p) for g in agent.objective_opt.param_groups for p in g["params"]}
    assert not objective_ids & critic_ids


def test_gradient_isolation_in_a_sac_update():
    from joint_helpers import update_checking_actor

    agent = tiny_agent(lambda enc: make_rae(RAEConfig(), enc, OBS_SHAPE, (2,)))
    batch = tiny_batch()
    # the reconstruction loss alone reaches the encoder's convolutions
    loss, _ = agent.objective.loss(agent.encoder, batch)
    loss.backward()
    assert all(
        p.grad is not None and p.grad.abs().sum() > 0 for p in agent.encoder.trunk.parameters()
    )
    agent.encoder.zero_grad(set_to_none=True)
    decoder_before = clone_params(agent.objective.decoder)
    metrics = update_checking_actor(agent, batch)
    assert metrics["encoder_had_grad"] == 1.0
    assert not same_params(agent.objective.decoder, decoder_before)
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())
    assert "rae/recon" in metrics


def test_rae_refuses_state_observations():
    with pytest.raises(ValueError, match="pixel observations"):
        make_rae(RAEConfig(), tiny_encoder(), (10,), (2,))


def test_bf16_update_runs_the_decoder_in_bf16_and_keeps_the_loss_fp32():
    from joint_helpers import ACTION_SPACE
    from visrep.agents.sac import SACConfig, make_sac

    torch.manual_seed(0)
    encoder = tiny_encoder()
    objective = make_rae(RAEConfig(), encoder, OBS_SHAPE, (2,))
    agent = make_sac(SACConfig(batch_size=8, hidden_dim=16), encoder, OBS_SHAPE, ACTION_SPACE,
                     torch.device("cpu"), objective=objective, precision="bf16", channels_last=True)
    seen = []
    agent.objective.decoder.deconvs[-1].register_forward_hook(lambda m, i, out: seen.append(out.dtype))
    before = clone_params(agent.objective.decoder)
    metrics = agent.update(tiny_batch(), 0)
    assert seen == [torch.bfloat16]  # the agent's autocast reaches the objective (it was fp32 before)
    assert agent.objective.decoder.deconvs[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())
    assert not same_params(agent.objective.decoder, before)
