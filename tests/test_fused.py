"""The fused bf16 conv + ReLU path of the conv encoder (visrep.accel.fused): same values as eager
bf16 autocast, gradients as close to fp32 as eager bf16's, used only where it applies."""

from __future__ import annotations

import copy

import pytest
import torch

import visrep.accel.fused as fused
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
            h = enc.encode_trunk(x)  # the channels_last map, which the head reads in place
            h = h.flatten(1) if nchw_gradient else h  # flattened: the last layer gets an NCHW gradient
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


def _onednn_conv_relu(x, weight, bias):
    w = weight.contiguous(memory_format=torch.channels_last)
    return torch.ops.mkldnn._convolution_pointwise(x, w, bias, [0, 0], [2, 2], [1, 1], 1, "relu", [], "")


def test_amx_convs_give_onednns_values():
    from visrep.accel import native

    if not native.amx_conv_available():
        pytest.skip("AMX conv kernels not in use (no AMX, no compiler, or VISREP_NATIVE=0)")
    g = torch.Generator().manual_seed(0)
    threads = torch.get_num_threads()
    cases = [  # (batch, C, H, W, O, bias, stride)
        (5, 9, 84, 84, 32, True, 2),  # the DrQ first conv
        (3, 3, 35, 33, 64, False, 2),  # 3 channels, 64 outputs, exactly one tile of 16 columns
        (2, 10, 40, 41, 32, True, 2),  # 30 of 32 tile columns, an overlapping last tile
        (5, 32, 41, 41, 32, True, 1),  # the DrQ inner convs
        (3, 64, 9, 12, 32, False, 1),  # two K tiles per tap, a small map: the batch's end read by copy
        (2, 32, 3, 3, 64, True, 1),  # one output pixel
    ]
    for b, c, h, w, o, with_bias, stride in cases:
        x = torch.randint(0, 256, (b, c, h, w), generator=g).to(torch.bfloat16)
        x = (x / 255 if stride == 1 else x).contiguous(memory_format=torch.channels_last)
        weight = (torch.randn(o, c, 3, 3, generator=g) / (255 if stride == 2 else 10)).to(torch.bfloat16)
        bias = torch.randn(o, generator=g).to(torch.bfloat16) if with_bias else None
        w_cl = weight.contiguous(memory_format=torch.channels_last)
        ref = torch.ops.mkldnn._convolution_pointwise(x, w_cl, bias, [0, 0], [stride] * 2, [1, 1], 1, "relu", [], "")
        for n in (1, 2):
            torch.set_num_threads(n)
            out = native.conv3x3_relu(x, weight, bias, stride)
            assert out is not None and out.is_contiguous(memory_format=torch.channels_last), (c, stride)
            torch.testing.assert_close(out.float(), ref.float(), rtol=2 ** -7, atol=0)
            assert (out == ref).float().mean() > 0.99  # fp32 accumulation either way: nearly all bit-equal
    torch.set_num_threads(threads)


def test_amx_convs_decline_what_they_do_not_cover():
    from visrep.accel import native

    cl = torch.channels_last
    x = torch.rand(2, 9, 84, 84).to(torch.bfloat16)
    w = torch.rand(32, 9, 3, 3).to(torch.bfloat16)
    assert native.conv3x3_relu(x, w, None, 2) is None  # NCHW input
    assert native.conv3x3_relu(x.float().contiguous(memory_format=cl), w, None, 2) is None  # fp32
    w48 = torch.rand(48, 9, 3, 3).to(torch.bfloat16)
    assert native.conv3x3_relu(x.contiguous(memory_format=cl), w48, None, 2) is None  # O % 32
    wide = torch.rand(2, 11, 84, 84).to(torch.bfloat16).contiguous(memory_format=cl)
    assert native.conv3x3_relu(wide, torch.rand(32, 11, 3, 3).to(torch.bfloat16), None, 2) is None  # 3 * 11 > 32
    narrow = torch.rand(2, 9, 84, 31).to(torch.bfloat16).contiguous(memory_format=cl)
    assert native.conv3x3_relu(narrow, w, None, 2) is None  # 15 output columns: less than one tile
    inner = torch.rand(2, 16, 20, 20).to(torch.bfloat16).contiguous(memory_format=cl)
    assert native.conv3x3_relu(inner, torch.rand(32, 16, 3, 3).to(torch.bfloat16), None, 1) is None  # C % 32
    assert native.conv3x3_relu(x.contiguous(memory_format=cl), w, None, 3) is None  # stride 3


def test_drq_encoder_on_the_amx_convs_matches_the_onednn_one(monkeypatch):
    from visrep.accel import native

    if not native.amx_conv_available():
        pytest.skip("AMX conv kernels not in use (no AMX, no compiler, or VISREP_NATIVE=0)")
    torch.manual_seed(0)
    enc = make_conv(ConvConfig(), (9, 84, 84)).to(memory_format=torch.channels_last)
    x = torch.randint(0, 256, (6, 9, 84, 84), dtype=torch.uint8).contiguous(memory_format=torch.channels_last)
    calls = []
    amx = native.conv3x3_relu
    monkeypatch.setattr(native, "conv3x3_relu", lambda *a: calls.append(a[-1]) or amx(*a))
    z_amx, g_amx = _run(enc, x)
    assert calls == [2, 1, 1, 1]  # all four convs, by stride
    monkeypatch.setattr(native, "conv3x3_relu", lambda *a: None)
    z_onednn, g_onednn = _run(enc, x)
    torch.testing.assert_close(z_amx, z_onednn, rtol=1e-2, atol=1e-2)
    for a, b in zip(g_amx, g_onednn):
        torch.testing.assert_close(a, b, rtol=2e-2, atol=1e-3 * b.abs().max().item())


def test_kernels_built_without_openmp_split_the_batch_themselves_and_agree(monkeypatch, tmp_path):
    from visrep import augment
    from visrep.accel import native

    if native.library() is None:
        pytest.skip("compiled kernels not in use (no compiler, or VISREP_NATIVE=0)")
    g = torch.Generator().manual_seed(1)
    x8 = torch.randint(0, 256, (5, 9, 84, 84), dtype=torch.uint8, generator=g)
    top, left = torch.randint(-4, 5, (5,), generator=g), torch.randint(-4, 5, (5,), generator=g)
    weight = (torch.randn(32, 9, 3, 3, generator=g) / 255).to(torch.bfloat16)
    with_openmp = native.shift_to_bf16_channels_last(x8, top, left)
    conv_openmp = native.conv3x3_relu(with_openmp, weight, None, 2)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(native, "FLAG_SETS", tuple(f for f in native.FLAG_SETS if "-fopenmp" not in f))
    native.library.cache_clear()
    native.amx_conv_available.cache_clear()
    try:
        assert native.library() is not None and not native.library().visrep_openmp()
        threads = torch.get_num_threads()
        torch.set_num_threads(2)  # two workers of visrep's own pool
        shifted = native.shift_to_bf16_channels_last(x8, top, left)
        assert torch.equal(shifted, with_openmp)
        assert torch.equal(shifted, augment._window(x8, top, left, 84, 84, True).to(torch.bfloat16))
        if conv_openmp is not None:
            assert torch.equal(native.conv3x3_relu(shifted, weight, None, 2), conv_openmp)
        torch.set_num_threads(threads)
    finally:
        native.library.cache_clear()
        native.amx_conv_available.cache_clear()
