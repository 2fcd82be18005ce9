"""Encoders: shapes, published parameter counts, normalisation, gradients, heads, bf16, weights."""

from __future__ import annotations

import math

import pytest
import torch
from safetensors.torch import save_file
from torch import nn

from visrep import config, registry
from visrep.encoders import make_encoder
from visrep.encoders.base import count_parameters, load_local_weights
from visrep.encoders.conv import Conv4Config, ConvConfig
from visrep.encoders.identity import IdentityConfig
from visrep.encoders.resnet import BLOCKS, ResNetConfig
from visrep.encoders.vgg import VGGConfig

PIXELS = (9, 84, 84)
SMALL = (9, 32, 32)  # keeps the heavy trunks fast (ResNet and VGG reach 1x1 at 32x32)


pytestmark = pytest.mark.usefixtures("one_thread")


def pixels(shape: tuple, batch: int = 2, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (batch, *shape), dtype=torch.uint8, generator=g)


# ---------------------------------------------------------------- published parameter counts
def conv(c_in: int, c_out: int, k: int, bias: bool = True) -> int:
    return c_in * c_out * k * k + (c_out if bias else 0)


def resnet_trunk(blocks: tuple[int, ...]) -> int:
    """Stem conv 7x7 (no bias) + BN, then BasicBlocks (two 3x3 convs + BNs; a 1x1 conv + BN
    downsample where the width changes), BN = 2 parameters per channel (He et al. 2016, Table 1)."""
    total, c_in = conv(3, 64, 7, bias=False) + 2 * 64, 64
    for stage, n in enumerate(blocks):
        width = 64 * 2**stage
        for _ in range(n):
            total += conv(c_in, width, 3, bias=False) + conv(width, width, 3, bias=False) + 2 * (2 * width)
            if c_in != width:
                total += conv(c_in, width, 1, bias=False) + 2 * width
            c_in = width
    return total


VGG11_WIDTHS = ((3, 64), (64, 128), (128, 256), (256, 256), (256, 512), (512, 512), (512, 512), (512, 512))


@pytest.mark.parametrize(
    "cfg, expected, published",
    [
        (ResNetConfig(depth=18, feature_dim=0), resnet_trunk((2, 2, 2, 2)), 11_176_512),  # torchvision resnet18 - fc
        (ResNetConfig(depth=34, feature_dim=0), resnet_trunk((3, 4, 6, 3)), 21_284_672),  # torchvision resnet34 - fc
        (VGGConfig(depth=11, feature_dim=0), sum(conv(a, b, 3) for a, b in VGG11_WIDTHS), 9_220_480),  # vgg11 features
    ],
    ids=["resnet18", "resnet34", "vgg11"],
)
def test_trunk_parameter_counts_match_published_architectures(cfg, expected, published):
    assert expected == published  # the count by hand is torchvision's
    encoder = make_encoder(cfg, (3, 84, 84))
    assert count_parameters(encoder.trunk) == expected
    assert encoder.trunk_dim == 512


def test_conv_encoder_parameter_count_by_hand():
    encoder = make_encoder(ConvConfig(), PIXELS)
    convs = (9 * 32 * 3 * 3 + 32) + 3 * (32 * 32 * 3 * 3 + 32)
    head = 39200 * 50 + 50 + 2 * 50  # Linear + LayerNorm (tanh has none)
    assert encoder.trunk_dim == 32 * 35 * 35 == 39200
    assert count_parameters(encoder) == convs + head
    assert count_parameters(encoder.head) == head


def test_resnet_and_vgg_flatten_pool_keep_the_last_feature_map():
    # AIC Sec. 4 flattens the map before the last pooling; a 1024 head on 4608 is slow to init
    resnet = make_encoder(ResNetConfig(pool="flatten", feature_dim=0), PIXELS)
    vgg = make_encoder(VGGConfig(pool="flatten", feature_dim=0), PIXELS)
    assert resnet.trunk_dim == 512 * 3 * 3 and vgg.trunk_dim == 512 * 2 * 2


# ---------------------------------------------------------------- shapes and contract
ALL_PIXEL_CFGS = [ConvConfig(), ConvConfig(depth=6, activation="elu"), ResNetConfig(),
                  ResNetConfig(depth=34, feature_dim=0), VGGConfig(batch_norm=True)]


@pytest.mark.parametrize("cfg", ALL_PIXEL_CFGS, ids=lambda c: f"{c.name}")
def test_shapes_and_attributes(cfg):
    encoder = make_encoder(cfg, SMALL).eval()
    obs = pixels(SMALL, batch=3)
    h = encoder.encode_trunk(obs)
    z = encoder(obs)
    assert h.shape == (3, encoder.trunk_dim) and z.shape == (3, encoder.repr_dim)
    assert z.dtype == torch.float32 and encoder.obs_shape == SMALL
    if cfg.name != "conv" and cfg.feature_dim:
        assert encoder.trunk_dim == 512 and encoder.repr_dim == 1024
    if cfg.feature_dim == 0:
        assert isinstance(encoder.head, nn.Identity) and encoder.repr_dim == encoder.trunk_dim


def test_conv_depth6_and_tanh_range():
    encoder = make_encoder(ConvConfig(depth=6), PIXELS)
    assert encoder.trunk_dim == 32 * 31 * 31
    z = encoder(pixels(PIXELS))
    assert z.abs().max() <= 1.0


@pytest.mark.parametrize("cfg", [ConvConfig(), ResNetConfig(), VGGConfig()], ids=lambda c: c.name)
def test_uint8_and_float_pixel_inputs_are_normalised_the_same(cfg):
    encoder = make_encoder(cfg, SMALL).eval()
    obs = pixels(SMALL)
    with torch.no_grad():
        torch.testing.assert_close(encoder(obs), encoder(obs.float()))


def test_identity_encoder_passes_float_states_through():
    encoder = make_encoder(IdentityConfig(), (5,))
    state = torch.randn(4, 5) * 300  # no /255 for states
    assert torch.equal(encoder(state), state)
    assert encoder.trunk_dim == encoder.repr_dim == 5
    assert isinstance(encoder.new_head(), nn.Identity)
    with pytest.raises(AssertionError, match="float"):
        encoder(state.to(torch.uint8))


@pytest.mark.parametrize("cfg", [ConvConfig(), ResNetConfig(), VGGConfig(batch_norm=True)],
                         ids=lambda c: c.name)
def test_gradient_reaches_every_encoder_parameter(cfg):
    encoder = make_encoder(cfg, SMALL)
    encoder(pixels(SMALL, batch=4)).square().sum().backward()
    dead = [n for n, p in encoder.named_parameters()
            if p.grad is None or not p.grad.abs().sum() > 0]
    assert not dead, f"no gradient reaches {dead}"


def test_new_head_is_fresh_and_independent():
    encoder = make_encoder(ConvConfig(), PIXELS)
    head = encoder.new_head()
    old = {k: v.clone() for k, v in encoder.head.state_dict().items()}
    shapes = {k: v.shape for k, v in old.items()}
    assert {k: v.shape for k, v in head.state_dict().items()} == shapes
    assert not torch.equal(head[0].weight, encoder.head[0].weight)  # freshly (re)initialised
    assert torch.count_nonzero(head[0].bias) == 0
    with torch.no_grad():
        head[0].weight.add_(1.0)
    assert all(torch.equal(encoder.head.state_dict()[k], v) for k, v in old.items())
    h = encoder.encode_trunk(pixels(PIXELS)).detach()
    assert head(h).shape == (2, 50)


def test_config_literals_are_validated():
    cls = registry.config_class("encoder", "resnet")
    assert config.build_dataclass(cls, {"depth": 34}, "encoder").depth == 34
    with pytest.raises(config.ConfigError, match="choose one of: 18, 34"):
        config.build_dataclass(cls, {"depth": 50}, "encoder")
    with pytest.raises(config.ConfigError, match="relu, elu"):
        conv = registry.config_class("encoder", "conv")
        config.build_dataclass(conv, {"activation": "gelu"}, "encoder")


# ---------------------------------------------------------------- precision and memory format
@pytest.mark.parametrize("cfg", [ConvConfig(), ResNetConfig(), VGGConfig()], ids=lambda c: c.name)
def test_bf16_autocast_and_channels_last_match_fp32(cfg):
    torch.manual_seed(0)
    encoder = make_encoder(cfg, SMALL).eval()
    obs = pixels(SMALL, batch=4)
    obs_cl = obs.contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        z = encoder(obs)
        torch.testing.assert_close(encoder(obs_cl), z, atol=1e-4, rtol=1e-4)
        encoder_cl = encoder.to(memory_format=torch.channels_last)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            z_bf16 = encoder_cl(obs_cl)
    assert torch.isfinite(z_bf16).all() and z_bf16.shape == z.shape
    # z is LayerNorm-scaled (std ~1); bf16 keeps ~3 significant digits (measured max error ~0.02)
    assert (z_bf16.float() - z).abs().max() < 0.06


def test_bf16_autocast_backward_runs():
    encoder = make_encoder(ConvConfig(), SMALL).to(memory_format=torch.channels_last)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        z = encoder(pixels(SMALL).contiguous(memory_format=torch.channels_last))
    z.float().square().mean().backward()
    assert all(p.grad is not None and p.grad.dtype == torch.float32 for p in encoder.parameters())


# ---------------------------------------------------------------- local weights
def test_safetensors_round_trip_through_config_weights(tmp_path):
    cfg = ResNetConfig(feature_dim=64)
    source = make_encoder(cfg, SMALL)
    path = tmp_path / "encoder.safetensors"
    save_file(source.state_dict(), str(path))  # a whole-encoder file: trunk.* and head.*
    loaded = make_encoder(ResNetConfig(feature_dim=64, weights=str(path)), SMALL)
    for key, value in source.trunk.state_dict().items():
        assert torch.equal(loaded.trunk.state_dict()[key], value), key
    assert not torch.equal(loaded.head[0].weight, source.head[0].weight)  # the head stays fresh

    trunk_path = tmp_path / "trunk.safetensors"
    save_file(source.trunk.state_dict(), str(trunk_path))
    target = make_encoder(cfg, SMALL)
    load_local_weights(target.trunk, trunk_path)
    assert torch.equal(target.trunk.conv1.weight, source.trunk.conv1.weight)


def test_torch_file_with_classifier_and_rgb_stem_is_inflated(tmp_path):
    rgb = make_encoder(VGGConfig(feature_dim=0), (3, 32, 32))
    state = dict(rgb.trunk.state_dict(), **{"classifier.0.weight": torch.zeros(4, 4)})
    path = tmp_path / "vgg11.pt"
    torch.save({"state_dict": state}, path)
    stacked = make_encoder(VGGConfig(feature_dim=0, weights=str(path)), (9, 32, 32))
    expected = rgb.trunk.features[0].weight.repeat(1, 3, 1, 1) / 3
    torch.testing.assert_close(stacked.trunk.features[0].weight, expected)
    frame = pixels((3, 32, 32))
    with torch.no_grad():  # a stack of three identical frames answers like the RGB trunk
        torch.testing.assert_close(stacked.encode_trunk(frame.repeat(1, 3, 1, 1)),
                                   rgb.encode_trunk(frame), atol=1e-4, rtol=1e-4)


def test_mismatched_weights_are_reported_clearly(tmp_path):
    path = tmp_path / "bad.safetensors"
    state = make_encoder(ConvConfig(channels=16), PIXELS).trunk.state_dict()
    state["extra.weight"] = torch.zeros(1)
    save_file(state, str(path))
    with pytest.raises(ValueError, match=r"unexpected 1: extra.weight.*shape mismatch") as err:
        make_encoder(ConvConfig(weights=str(path)), PIXELS)
    assert "convs.0.weight: file (16, 9, 3, 3) vs model (32, 9, 3, 3)" in str(err.value)
    with pytest.raises(FileNotFoundError, match="local files only"):
        make_encoder(ConvConfig(weights=str(tmp_path / "missing.pt")), PIXELS)


def test_map_linear_reads_a_channels_last_map_in_place_with_flatten_semantics():
    from visrep.accel import MapLinear

    torch.manual_seed(0)
    lin = MapLinear(6 * 4 * 3, 5, map_shape=(6, 4, 3))
    fmap = torch.randn(2, 6, 4, 3).contiguous(memory_format=torch.channels_last).requires_grad_()
    y = lin(fmap)
    y.square().sum().backward()
    grad_map = fmap.grad.clone()
    grad_w = lin.to_flat_order(lin.weight.grad)
    lin.weight.grad, fmap.grad = None, None
    flat_w = lin.flat_weight().detach().requires_grad_()
    ref = torch.nn.functional.linear(fmap.flatten(1), flat_w, lin.bias)  # the NCHW-flatten meaning
    ref.square().sum().backward()
    assert torch.allclose(y, ref, atol=1e-6)
    assert torch.allclose(grad_w, flat_w.grad, atol=1e-5) and torch.allclose(grad_map, fmap.grad, atol=1e-6)
    assert grad_map.is_contiguous(memory_format=torch.channels_last)  # no NCHW gradient into the trunk
    assert torch.allclose(lin(fmap.flatten(1)), ref, atol=1e-6)  # the 2-d path: NCHW-flatten input
    assert torch.allclose(lin(fmap.contiguous()), ref, atol=1e-6)  # an NCHW map is flattened as usual
    with torch.autocast("cpu", torch.bfloat16):
        assert lin(fmap).dtype == torch.bfloat16 and lin(fmap.flatten(1)).dtype == torch.bfloat16
    # stored in (H, W, C) order: weight[o, (h, w, c)] == flat_weight[o, (c, h, w)]
    assert torch.equal(lin.weight.view(5, 4, 3, 6)[1, 2, 0, 3], lin.flat_weight().view(5, 6, 4, 3)[1, 3, 2, 0])


def test_map_linear_state_dict_holds_the_flatten_meaning():
    from visrep.accel import MapLinear

    torch.manual_seed(0)
    lin = MapLinear(6 * 4 * 3, 5, map_shape=(6, 4, 3))
    plain = torch.nn.Linear(6 * 4 * 3, 5)
    plain.load_state_dict(lin.state_dict())  # a file written by a MapLinear reads as a plain Linear
    x = torch.randn(3, 6, 4, 3)
    assert torch.allclose(plain(x.flatten(1)), lin(x.contiguous(memory_format=torch.channels_last)), atol=1e-6)
    other = MapLinear(6 * 4 * 3, 5, map_shape=(6, 4, 3))
    other.load_state_dict(plain.state_dict())  # and a plain Linear's weights load into a MapLinear
    assert torch.equal(other.weight, lin.weight) and torch.equal(other.state_dict()["weight"], plain.weight)
    assert not torch.equal(lin.weight, plain.weight)  # (the storage order differs from the meaning)
    from visrep.encoders.base import make_head

    torch.manual_seed(1)
    head = make_head(72, 5, True, True, map_shape=(6, 4, 3))
    torch.manual_seed(1)
    assert torch.equal(head[0].flat_weight(), make_head(72, 5, True, True)[0].weight)  # same init as a flat head


def test_encoder_maps_and_flat_features_agree():
    from visrep.encoders.base import normalise_pixels
    from visrep.encoders.conv import ConvConfig, make_conv

    torch.manual_seed(0)
    enc = make_conv(ConvConfig(depth=2, channels=8, feature_dim=6), (3, 20, 20)).to(memory_format=torch.channels_last)
    obs = torch.randint(0, 256, (4, 3, 20, 20), dtype=torch.uint8).contiguous(memory_format=torch.channels_last)
    fmap = enc.encode_trunk(obs)  # channels_last: the trunk's map, which the heads read in place
    flat = enc.trunk(normalise_pixels(obs)).flatten(1)
    assert fmap.ndim == 4 and flat.shape == (4, enc.trunk_dim) and torch.equal(fmap.flatten(1), flat)
    assert torch.allclose(enc.head(fmap), enc.head(flat), atol=1e-6)
    assert torch.allclose(enc(obs), enc.head(flat), atol=1e-6)
    no_head = make_conv(ConvConfig(depth=2, channels=8, feature_dim=0), (3, 20, 20))
    assert no_head.encode_trunk(obs).ndim == 2  # an identity head needs flat features
    nchw = make_conv(ConvConfig(depth=2, channels=8, feature_dim=6), (3, 20, 20))
    assert nchw.encode_trunk(obs.contiguous()).shape == (4, nchw.trunk_dim)  # an NCHW map: a free flat view


# ---------------------------------------------------------------- AIC's heavy encoders (Sec. 4)
def out_size(size: int, kernel: int, stride: int, padding: int) -> int:
    """Spatial size after a conv / pool (floor mode)."""
    return (size + 2 * padding - kernel) // stride + 1


def resnet_map(h: int, w: int) -> tuple[int, int]:
    """7x7/2 pad-3 stem, 3x3/2 pad-1 max-pool, then stride-2 3x3 pad-1 convs opening stages 2-4."""
    sizes = []
    for size in (h, w):
        size = out_size(out_size(size, 7, 2, 3), 3, 2, 1)
        for _ in range(3):
            size = out_size(size, 3, 2, 1)
        sizes.append(size)
    return sizes[0], sizes[1]


def vgg_map(h: int, w: int, pools: int) -> tuple[int, int]:
    return h // 2**pools, w // 2**pools  # 3x3 pad-1 convs keep the size, each 2x2/2 pool floors a half


def aic_head(trunk_dim: int) -> int:
    return trunk_dim * 1024 + 1024 + 2 * 1024  # Linear -> 1024 (+ bias), LayerNorm (weight + bias)


STEM_9 = conv(9, 64, 7, bias=False) - conv(3, 64, 7, bias=False)  # a 9-channel stack's extra stem weights
CONV4 = (9 * 32 * 9 + 32) + 3 * (32 * 32 * 9 + 32)  # DrQ geometry: 3x3, 32 ch, stride 2 then 1


@pytest.mark.parametrize("shape", [(9, 84, 84), (9, 84, 420)], ids=["84x84", "84x420"])
@pytest.mark.parametrize("name", ["conv4", "vgg11", "resnet18", "resnet34"])
def test_aic_encoders_flatten_before_the_last_pooling_layer(name, shape):
    # trunks built for real with feature_dim=0 (a 1024 head over up to 227k inputs is slow to
    # initialise); the head's count, Linear + LayerNorm, is then the formula aic_head
    _, h, w = shape
    if name == "conv4":
        cfg, trunk = Conv4Config(feature_dim=0), CONV4
        mh, mw = out_size(h, 3, 2, 0) - 6, out_size(w, 3, 2, 0) - 6  # three stride-1 unpadded convs
        trunk_dim = 32 * mh * mw
    elif name == "vgg11":
        cfg = VGGConfig(pool="before_last", feature_dim=0)
        trunk = sum(conv(a, b, 3) for a, b in VGG11_WIDTHS) + (9 - 3) * 64 * 9
        trunk_dim = 512 * math.prod(vgg_map(h, w, pools=4))  # the fifth max-pool is not applied
    else:
        depth = int(name[-2:])
        cfg = ResNetConfig(depth=depth, pool="before_last", feature_dim=0)
        trunk = resnet_trunk(BLOCKS[depth]) + STEM_9
        trunk_dim = 512 * math.prod(resnet_map(h, w))  # the global average pool is not applied
    encoder = make_encoder(cfg, shape)
    assert encoder.trunk_dim == trunk_dim and count_parameters(encoder.trunk) == trunk
    expected = {("conv4", 84): 39_200, ("conv4", 420): 227_360, ("vgg11", 84): 12_800, ("vgg11", 420): 66_560,
                ("resnet18", 84): 4_608, ("resnet18", 420): 21_504, ("resnet34", 84): 4_608,
                ("resnet34", 420): 21_504}
    assert trunk_dim == expected[(name, w)]  # totals with the head: docs/methods/encoders.md


def test_aic_head_count_is_linear_plus_layer_norm():
    encoder = make_encoder(ResNetConfig(pool="before_last", width=8), SMALL)  # 64 x 1 x 1 map at 32x32
    assert encoder.trunk_dim == 64 and encoder.repr_dim == 1024
    assert count_parameters(encoder.head) == aic_head(64)
    assert isinstance(encoder.head[-1], nn.LayerNorm) and len(encoder.head) == 2  # no tanh (AIC)
    conv4 = make_encoder(Conv4Config(channels=4), (9, 16, 16))
    assert conv4.trunk_dim == 4 * 1 * 1 and count_parameters(conv4.head) == aic_head(4) and len(conv4.head) == 2
