"""CURL's accuracy metric: the fraction of anchors whose highest logit is their own positive (row-wise
argmax on the diagonal), always in [0, 1]; a hand case that a column-wise argmax or a count would miss."""

from __future__ import annotations

import torch
from torch import nn

from visrep.encoders.conv import ConvConfig, make_conv
from visrep.objectives.curl import CURLConfig, make_curl
from visrep.types import Batch

OBS = (3, 16, 16)


class _FixedKeys(nn.Module):
    """A key encoder that returns the given keys whatever it is shown."""

    def __init__(self, keys: torch.Tensor):
        super().__init__()
        self.register_buffer("keys", keys)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.keys


def _curl(dim: int):
    encoder = make_conv(ConvConfig(depth=1, channels=4, feature_dim=dim), OBS)
    curl = make_curl(CURLConfig(augment="none"), encoder, OBS, (2,))
    with torch.no_grad():
        curl.weight.copy_(torch.eye(dim))  # logits = z @ keys.T
    return encoder, curl


def _batch(n: int) -> Batch:
    obs = torch.randint(0, 256, (n, *OBS), dtype=torch.uint8)
    return Batch(obs=obs, action=torch.zeros(n, 2), reward=torch.zeros(n, 1), discount=torch.ones(n, 1),
                 next_obs=obs)


def test_accuracy_is_the_row_wise_hit_rate_by_hand():
    encoder, curl = _curl(3)
    curl.key_encoder = _FixedKeys(torch.eye(3))
    # logits = z (each row's max is already 0, so CURL's max-subtraction keeps it): row argmax 0, 0, 2 ->
    # anchors 0 and 2 find their positive (2/3); a column-wise argmax finds 0, 1, 2 (1.0), a count 2
    z = torch.tensor([[0.0, -1.0, -1.0], [0.0, -0.5, -9.0], [-9.0, -9.0, 0.0]])
    _, metrics = curl.loss(encoder, _batch(3), z=z)
    assert abs(metrics["curl/accuracy"] - 2 / 3) < 1e-6, metrics


def test_accuracy_is_one_when_every_anchor_matches_and_zero_when_none_does():
    encoder, curl = _curl(4)
    keys = torch.eye(4)
    curl.key_encoder = _FixedKeys(keys)
    assert curl.loss(encoder, _batch(4), z=keys * 3)[1]["curl/accuracy"] == 1.0
    assert curl.loss(encoder, _batch(4), z=keys.roll(1, dims=0))[1]["curl/accuracy"] == 0.0


def test_accuracy_stays_in_the_unit_interval_on_real_encoders():
    torch.manual_seed(0)
    encoder, curl = _curl(8)
    for n in (2, 5, 16):
        _, metrics = curl.loss(encoder, _batch(n))
        assert 0.0 <= metrics["curl/accuracy"] <= 1.0, metrics
        hits = metrics["curl/accuracy"] * n
        assert abs(hits - round(hits)) < 1e-5, metrics  # a fraction of n anchors
