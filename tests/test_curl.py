"""CURL (docs/methods/curl.md): InfoNCE against a hand-computed value, the momentum key encoder
moves by tau only and never by gradient, gradient flow inside a SAC update."""

from __future__ import annotations

import copy
import math

import pytest
import torch

from joint_helpers import (
    OBS_SHAPE,
    clone_params,
    same_params,
    tiny_agent,
    tiny_batch,
    tiny_encoder,
    update_checking_actor,
)
from visrep import augment
from visrep.objectives.curl import CURLConfig, make_curl
from visrep.objectives.functional import info_nce
from visrep.objectives.joint_functional import curl_logits
from visrep.ops import soft_update_

pytestmark = pytest.mark.usefixtures("one_thread")


def test_infonce_by_hand():
    z_a = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    z_k = torch.tensor([[1.0, 1.0], [0.0, 1.0]])
    w = torch.tensor([[1.0, 0.0], [0.0, 0.5]])
    # z_a W z_k^T = [[1, 0], [1, 1]]; minus the row max: [[0, -1], [0, 0]]
    logits = curl_logits(z_a, z_k, w)
    assert torch.allclose(logits, torch.tensor([[0.0, -1.0], [0.0, 0.0]]))
    row0 = -0.0 + math.log(math.exp(0.0) + math.exp(-1.0))
    row1 = -0.0 + math.log(2.0)
    assert info_nce(logits, subtract_log_k=False).item() == pytest.approx((row0 + row1) / 2)


def test_row_max_subtraction_changes_nothing_but_stability():
    z_a, z_k, w = torch.randn(5, 3) * 30, torch.randn(5, 3) * 30, torch.randn(3, 3)
    raw = z_a @ w @ z_k.T
    reference = torch.nn.functional.cross_entropy(raw.double(), torch.arange(5))
    assert info_nce(curl_logits(z_a, z_k, w), subtract_log_k=False).item() == pytest.approx(reference.item(), rel=1e-4)
    assert (curl_logits(z_a, z_k, w).max(dim=1).values == 0).all()


def test_curl_loss_matches_a_hand_computation():
    encoder = tiny_encoder()
    curl = make_curl(CURLConfig(augment="none"), encoder, OBS_SHAPE, (2,))
    batch = tiny_batch()
    z = encoder(batch.obs)
    loss, metrics = curl.loss(encoder, batch, z=z)
    with torch.no_grad():
        keys = curl.key_encoder(batch.obs)
    logits = z @ curl.weight @ keys.T
    expected = -torch.log_softmax(logits, dim=1).diagonal().mean()
    assert loss.item() == pytest.approx(expected.item(), rel=1e-5)
    assert 0.0 <= metrics["curl/accuracy"] <= 1.0


def test_curl_builds_its_own_views_from_the_raw_batch():
    """Without z the objective encodes an anchor view it builds; with augment=none that view is obs,
    so the loss equals the one-pass loss on the reused z. With shift, each view is a fresh draw of
    ``augment.build`` (the agents' builder)."""
    encoder = tiny_encoder()
    plain = make_curl(CURLConfig(augment="none"), encoder, OBS_SHAPE, (2,))
    batch = tiny_batch()
    own, _ = plain.loss(encoder, batch)
    reused, _ = plain.loss(encoder, batch, z=encoder(batch.obs))
    assert torch.equal(own, reused)
    shifted = make_curl(CURLConfig(augment="shift", augment_pad=2), encoder, OBS_SHAPE, (2,))
    torch.manual_seed(5)
    first = shifted.view(batch.obs)
    torch.manual_seed(5)
    assert torch.equal(first, augment.random_shift(batch.obs, pad=2))
    assert not torch.equal(shifted.view(batch.obs), shifted.view(batch.obs))
    assert first.shape == batch.obs.shape and first.dtype == torch.uint8


def test_key_encoder_update_is_the_shared_ema():
    encoder = tiny_encoder()
    curl = make_curl(CURLConfig(tau=0.05), encoder, OBS_SHAPE, (2,))
    with torch.no_grad():
        for p in encoder.parameters():
            p.add_(1.0)
    expected = copy.deepcopy(curl.key_encoder)
    soft_update_(expected, encoder, 0.05)
    curl.after_update(encoder)
    assert same_params(curl.key_encoder, clone_params(expected))


def test_key_encoder_moves_by_tau_only():
    encoder = tiny_encoder()
    curl = make_curl(CURLConfig(tau=0.05), encoder, OBS_SHAPE, (2,))
    assert all(not p.requires_grad for p in curl.key_encoder.parameters())
    opt_ids = {id(p) for g in curl.make_optimizer().param_groups for p in g["params"]}
    assert opt_ids == {id(curl.weight)}
    with torch.no_grad():  # move the online encoder away from the key encoder
        for p in encoder.parameters():
            p.add_(torch.randn_like(p))
    key_before, online = clone_params(curl.key_encoder), clone_params(encoder)
    loss, _ = curl.loss(encoder, tiny_batch())
    loss.backward()
    assert all(p.grad is None for p in curl.key_encoder.parameters())  # no gradient reaches it
    assert same_params(curl.key_encoder, key_before)
    curl.after_update(encoder)
    for name, value in curl.key_encoder.named_parameters():
        assert torch.allclose(value, 0.95 * key_before[name] + 0.05 * online[name], atol=1e-6)


def test_key_encoder_tracks_the_encoder_inside_sac():
    agent = tiny_agent(lambda enc: make_curl(CURLConfig(), enc, OBS_SHAPE, (2,)), augment="shift")
    key_before = clone_params(agent.objective.key_encoder)
    metrics = update_checking_actor(agent, tiny_batch())
    assert metrics["encoder_had_grad"] == 1.0 and "curl/loss" in metrics
    online = dict(agent.encoder.named_parameters())
    for name, value in agent.objective.key_encoder.named_parameters():
        expected = 0.95 * key_before[name] + 0.05 * online[name].detach()
        assert torch.allclose(value, expected, atol=1e-6), name


def test_curl_gradient_reaches_encoder_and_w():
    encoder = tiny_encoder()
    curl = make_curl(CURLConfig(), encoder, OBS_SHAPE, (2,))
    loss, _ = curl.loss(encoder, tiny_batch())
    loss.backward()
    assert curl.weight.grad is not None and curl.weight.grad.abs().sum() > 0
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder.trunk.parameters())


def test_sync_targets_copies_the_encoder():
    encoder = tiny_encoder()
    curl = make_curl(CURLConfig(), encoder, OBS_SHAPE, (2,))
    with torch.no_grad():
        for p in encoder.parameters():
            p.add_(1.0)
    curl.sync_targets(encoder)
    assert same_params(curl.key_encoder, clone_params(encoder))
