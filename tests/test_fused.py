"""The fused bf16 conv + ReLU path of the conv encoder (visrep.encoders.fused): same values as eager
bf16 autocast, gradients as close to fp32 as eager bf16's, used only where it applies."""

from __future__ import annotations

import copy

import pytest
import torch

import visrep.encoders.fused as fused
from visrep.encoders.conv import ConvConfig, make_conv

pytestmark = pytest.mark.skipif(not fused.fused_available(), reason="this torch build has no oneDNN pointwise conv")


def _pair():
    torch.manual_seed(0)
    enc = make_conv(ConvConfig(depth=3, channels=8, feature_dim=6), (6, 24, 24)).to(memory_format=torch.channels_last)
    eager = copy.deepcopy(enc)
    eager.trunk.fuse_relu = False
    x = torch.randint(0, 256, (4, 6, 24, 24), dtype=torch.uint8).contiguous(memory_format=torch.channels_last)
    return enc, eager, x


def _run(encoder, x, bf16=True):
    encoder.zero_grad(set_to_none=True)
    with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
        z = encoder(x)
    z.float().pow(2).sum().backward()
    return z.float().detach(), [p.grad.clone() for p in encoder.parameters()]


def test_fused_path_is_taken_only_for_bf16_channels_last(monkeypatch):
    enc, _, x = _pair()
    calls = []
    forward = fused._ConvReLU.forward
    monkeypatch.setattr(fused._ConvReLU, "forward", staticmethod(lambda ctx, *a: calls.append(1) or forward(ctx, *a)))
    _run(enc, x)
    assert len(calls) == 3  # one kernel per conv layer
    _run(enc, x, bf16=False)  # fp32: eager
    _run(enc, x.contiguous())  # NCHW input: eager
    assert len(calls) == 3


def test_fused_values_and_gradients_match_eager_bf16():
    enc, eager, x = _pair()
    z32, g32 = _run(eager, x, bf16=False)
    z_fused, g_fused = _run(enc, x)
    z_eager, g_eager = _run(eager, x)
    # the folded 1/255 rounds differently in bf16, so compare both against fp32 at bf16 tolerance
    assert (z_fused - z32).abs().max() <= 2 * (z_eager - z32).abs().max() + 1e-2
    for a, b, ref in zip(g_fused, g_eager, g32):
        assert torch.isfinite(a).all()
        assert (a - ref).norm() <= 2 * (b - ref).norm() + 1e-2 * ref.norm()


@pytest.mark.parametrize("nchw_gradient", [False, True])
def test_in_place_relu_masks_give_the_same_gradients_bit_for_bit(monkeypatch, nchw_gradient):
    enc, _, x = _pair()

    def grads():
        enc.zero_grad(set_to_none=True)
        with torch.autocast("cpu", torch.bfloat16):
            h = enc.encode_trunk(x, flat=nchw_gradient)  # flat: the last layer gets an NCHW gradient
            z = enc.head(h)
        z.float().pow(2).sum().backward()
        return [p.grad.clone() for p in enc.parameters()]

    in_place = grads()
    out_of_place = fused.relu_backward
    monkeypatch.setattr(fused, "relu_backward", lambda g, o, inplace=False: out_of_place(g, o))
    for a, b in zip(in_place, grads(), strict=True):
        assert torch.equal(a, b)


def test_fused_layer_equals_eager_conv_relu_exactly_and_takes_nchw_gradients():
    torch.manual_seed(1)
    conv = torch.nn.Conv2d(4, 5, 3, stride=2).to(memory_format=torch.channels_last)
    x = torch.rand(3, 4, 11, 11).to(torch.bfloat16).contiguous(memory_format=torch.channels_last)
    x.requires_grad_()
    with torch.autocast("cpu", torch.bfloat16):
        out = fused.conv_relu(conv, x)
        ref = torch.relu(conv(x))
    assert torch.equal(out, ref)
    grad = torch.randn(out.shape).to(torch.bfloat16)  # NCHW, as the flatten's backward sends it
    gx, gw = torch.autograd.grad(out, (x, conv.weight), grad)
    rx, rw = torch.autograd.grad(ref, (x, conv.weight), grad)
    assert torch.allclose(gx.float(), rx.float(), atol=1e-2, rtol=1e-2)
    assert torch.allclose(gw, rw, atol=1e-2, rtol=1e-2)


@pytest.mark.parametrize("fmt", [torch.channels_last, torch.contiguous_format])
def test_int16_relu_backward_is_bit_identical_to_threshold_backward(fmt):
    torch.manual_seed(2)
    out = torch.relu(torch.randn(3, 4, 5, 5)).bfloat16().contiguous(memory_format=fmt)
    out[0, 0, 0, 0] = 0.0
    out[0, 0, 0, 1] = -0.0  # a ReLU may emit -0: not > 0, so its gradient is 0 too
    grad = torch.randn(3, 4, 5, 5).bfloat16().contiguous(memory_format=fmt)
    expected = torch.ops.aten.threshold_backward(grad, out, 0)
    got = fused.relu_backward(grad, out)
    assert got.dtype == torch.bfloat16 and torch.equal(got.view(torch.int16), expected.view(torch.int16))
    assert got[0, 0, 0, 1] == 0 and got.stride() == grad.stride()
    # fp32 (and mixed layouts) take the float kernel
    assert torch.equal(fused.relu_backward(grad.float(), out.float()), expected.float())
