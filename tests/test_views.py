"""Views (docs/methods/views.md): each augmentation against hand-computed values, per-frame colour
parameters on stacks, seeding, two views that differ, a shape-changing crop an encoder accepts, and
the one augmentation builder agents and CURL share."""

from __future__ import annotations

import math

import pytest
import torch

from visrep import augment, views
from visrep.encoders.conv import ConvConfig, make_conv
from visrep.errors import ConfigError
from visrep.views import ViewPipeline, ViewStep


def seeded(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def constant(value: float, shape=(2, 6, 5, 5), dtype=torch.uint8) -> torch.Tensor:
    return torch.full(shape, value, dtype=dtype)


def test_flip_mirrors_each_row():
    x = torch.arange(6, dtype=torch.uint8).view(1, 1, 2, 3).expand(1, 3, 2, 3)
    out = augment.get("flip")(x)
    assert out.dtype == torch.uint8 and out[0, 0].tolist() == [[2, 1, 0], [5, 4, 3]]


def test_grayscale_uses_bt601_weights_per_frame():
    frame = torch.tensor([100.0, 50.0, 200.0]).view(1, 3, 1, 1)
    stack = torch.cat([frame, frame.flip(1)], dim=1)  # two RGB frames: (100, 50, 200), (200, 50, 100)
    out = views.grayscale(stack)
    first, second = 0.299 * 100 + 0.587 * 50 + 0.114 * 200, 0.299 * 200 + 0.587 * 50 + 0.114 * 100
    torch.testing.assert_close(out.flatten(), torch.tensor([first] * 3 + [second] * 3))
    assert views.grayscale(stack.to(torch.uint8)).flatten().tolist() == [round(first)] * 3 + [round(second)] * 3


def test_brightness_scales_a_constant_image_and_clamps():
    frames = constant(100.0, (2, 1, 3, 2, 2), torch.float32)
    out = views.adjust_brightness(frames, torch.tensor([1.5, 3.0]))
    assert out[0].eq(150.0).all() and out[1].eq(255.0).all()


def test_contrast_and_saturation_blend_towards_grey():
    frames = torch.tensor([[[[[200.0, 0.0]], [[200.0, 0.0]], [[200.0, 0.0]]]]])  # (1, 1, 3, 1, 2), mean 100
    torch.testing.assert_close(views.adjust_contrast(frames, torch.tensor([0.5])).flatten(),
                               torch.tensor([150.0, 50.0] * 3))
    two_frames = torch.stack([torch.full((3, 1, 2), 40.0), torch.full((3, 1, 2), 90.0)])[None]  # (1, 2, 3, 1, 2)
    grey = views.adjust_contrast(two_frames, torch.tensor([0.0]))  # factor 0: each frame its own mean
    torch.testing.assert_close(grey[0, :, 0, 0, 0], torch.tensor([40.0, 90.0]))
    red = torch.tensor([255.0, 0.0, 0.0]).view(1, 1, 3, 1, 1)
    luma = 0.299 * 255
    torch.testing.assert_close(views.adjust_saturation(red, torch.tensor([0.0])).flatten(), torch.full((3,), luma))
    torch.testing.assert_close(views.adjust_saturation(red, torch.tensor([0.5])).flatten(),
                               torch.tensor([0.5 * 255 + 0.5 * luma, 0.5 * luma, 0.5 * luma]))


def test_hue_rotates_red_to_green_and_blue():
    red = torch.tensor([255.0, 0.0, 0.0]).view(1, 1, 3, 1, 1).expand(3, 1, 3, 1, 1)
    out = views.adjust_hue(red, torch.tensor([1 / 3, 2 / 3 - 1, 0.0])).reshape(3, 3)
    torch.testing.assert_close(out, torch.tensor([[0.0, 255.0, 0.0], [0.0, 0.0, 255.0], [255.0, 0.0, 0.0]]),
                               atol=1e-3, rtol=0)


def test_colour_jitter_gives_every_frame_of_a_stack_the_same_factors():
    frame = torch.randint(0, 256, (4, 3, 8, 8), generator=seeded(1), dtype=torch.uint8)
    stack = torch.cat([frame, frame, frame], dim=1)  # three identical RGB frames per sample
    out = views.color_jitter(stack, generator=seeded(2))
    assert out.dtype == torch.uint8 and out.shape == stack.shape
    assert torch.equal(out[:, :3], out[:, 3:6]) and torch.equal(out[:, :3], out[:, 6:])
    assert not torch.equal(out, stack)
    bright = views.color_jitter(constant(100, (4, 3, 2, 2)), 0.4, 0.0, 0.0, 0.0, generator=seeded(2))
    assert len(set(bright[:, 0, 0, 0].tolist())) == 4  # ... and each sample its own


def test_colour_jitter_with_zero_strength_is_identity():
    x = torch.randint(0, 256, (3, 6, 7, 7), generator=seeded(3), dtype=torch.uint8)
    assert torch.equal(views.color_jitter(x, 0.0, 0.0, 0.0, 0.0), x)


def test_blur_keeps_a_constant_image_and_spreads_a_point_by_hand():
    assert torch.equal(views.gaussian_blur(constant(77), generator=seeded()), constant(77))
    point = torch.zeros(1, 1, 5, 5)
    point[0, 0, 2, 2] = 100.0
    sigma = 0.8
    out = views.gaussian_blur(point, sigma=(sigma, sigma), kernel_size=3)
    side = math.exp(-1 / (2 * sigma**2))
    w_mid, w_side = 1 / (1 + 2 * side), side / (1 + 2 * side)
    assert out[0, 0, 2, 2].item() == pytest.approx(100 * w_mid**2, rel=1e-5)
    assert out[0, 0, 2, 3].item() == pytest.approx(100 * w_mid * w_side, rel=1e-5)
    assert out[0, 0, 1, 1].item() == pytest.approx(100 * w_side**2, rel=1e-5)
    assert out.sum().item() == pytest.approx(100.0, rel=1e-5)  # normalised kernel, point away from the border


def test_solarize_inverts_bright_pixels_only():
    x = torch.tensor([0, 127, 128, 255], dtype=torch.uint8).view(1, 1, 1, 4)
    assert views.solarize(x).flatten().tolist() == [0, 127, 127, 0]


def test_inception_crop_of_the_whole_image_is_the_image_and_changes_shape():
    x = torch.randint(0, 256, (2, 3, 12, 12), generator=seeded(4), dtype=torch.uint8)
    whole = views.inception_crop(x, 12, scale=(1.0, 1.0), ratio=(1.0, 1.0), generator=seeded())
    torch.testing.assert_close(whole, x.float(), atol=1e-3, rtol=0)
    columns = torch.arange(12.0).expand(1, 3, 12, 12)
    wide = views.inception_crop(columns, (6, 12), scale=(0.5, 0.5), ratio=(2.0, 2.0), generator=seeded())
    torch.testing.assert_close(wide, columns[:, :, :6], atol=1e-4, rtol=0)  # ratio w/h 2: full width, half height
    small = views.inception_crop(x, (8, 6), generator=seeded())
    assert small.shape == (2, 3, 8, 6) and small.dtype == torch.float32


def test_pipeline_is_reproducible_and_two_views_differ():
    x = torch.randint(0, 256, (8, 6, 16, 16), generator=seeded(5), dtype=torch.uint8)
    first, second = views.byol_views(12)
    a1, b1 = views.two_views(x, first, second, generator=seeded(7))
    a2, b2 = views.two_views(x, first, second, generator=seeded(7))
    assert torch.equal(a1, a2) and torch.equal(b1, b2)  # the same seed, the same views
    assert a1.shape == b1.shape == (8, 6, 12, 12)
    assert not torch.equal(a1, b1)  # two differently augmented views of each image
    flipped, plain = views.two_views(x, ViewPipeline([ViewStep("flip")]), ViewPipeline([ViewStep("none")]))
    assert torch.equal(flipped, x.flip(-1)) and torch.equal(plain, x)  # each view its own pipeline
    same_pipeline = views.two_views(x, first, generator=seeded(7))
    assert not torch.equal(*same_pipeline)  # one pipeline twice: independent draws


def test_step_probability_applies_to_a_subset_and_leaves_the_rest_exact():
    x = torch.randint(0, 256, (64, 3, 4, 4), generator=seeded(6), dtype=torch.uint8)
    out = ViewPipeline([ViewStep("flip", p=0.5)])(x, seeded(8))
    flipped = (out == x.flip(-1)).flatten(1).all(1)
    kept = (out == x).flatten(1).all(1)
    assert (flipped | kept).all() and 16 < int(flipped.sum()) < 48
    assert torch.equal(ViewPipeline([ViewStep("flip", p=0.0)])(x, seeded(8)), x)


def test_shape_changing_crop_to_a_size_the_encoder_accepts():
    pipeline = ViewPipeline([ViewStep("inception_crop", options={"size": 20}), ViewStep("grayscale", 0.2)])
    view_shape = pipeline.output_shape((9, 24, 24))
    assert view_shape == (9, 20, 20)
    encoder = make_conv(ConvConfig(depth=2, channels=4, feature_dim=8), view_shape)
    views.check_encoder_accepts(encoder, view_shape)
    x = torch.randint(0, 256, (4, 9, 24, 24), generator=seeded(9), dtype=torch.uint8)
    assert encoder(pipeline(x, seeded())).shape == (4, 8)
    wrong = make_conv(ConvConfig(depth=2, channels=4, feature_dim=8), (9, 24, 24))
    with pytest.raises(ConfigError, match=r"does not accept views of shape \(9, 20, 20\)"):
        views.check_encoder_accepts(wrong, view_shape)
    with pytest.raises(ConfigError, match="changes the shape"):
        ViewPipeline([ViewStep("inception_crop", p=0.5, options={"size": 20})])(x, seeded())


def test_pipeline_refuses_bad_steps_in_one_line():
    with pytest.raises(ConfigError, match="p=1.5 must be in"):
        ViewPipeline([ViewStep("flip", p=1.5)])
    with pytest.raises(ConfigError, match="unknown augmentation 'colour_jitter'.*did you mean 'color_jitter'"):
        ViewPipeline([ViewStep("colour_jitter")])


# ---------------------------------------------------------------- the one builder
def test_build_is_what_agents_and_curl_name():
    x = torch.randint(0, 256, (4, 9, 16, 16), generator=seeded(10), dtype=torch.uint8)
    shift = augment.build("shift", pad=2, channels_last=True, dtype=torch.bfloat16)
    reference = augment.random_shift(x, pad=2, generator=seeded(1), channels_last=True, dtype=torch.bfloat16)
    out = shift(x, generator=seeded(1))
    assert torch.equal(out, reference) and out.dtype == torch.bfloat16
    assert out.is_contiguous(memory_format=torch.channels_last)
    crop = augment.build("resized_crop", pad=2)(x, generator=seeded(1))
    torch.testing.assert_close(crop, augment.random_resized_crop(x, min_size=12, generator=seeded(1)))
    assert augment.build("none")(x) is x
    with pytest.raises(ConfigError, match="resized_crop' takes its size from pad"):
        augment.build("resized_crop", min_size=3)
