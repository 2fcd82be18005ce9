"""Views for self-supervised objectives: colour, blur and crop augmentations and a view pipeline.

Docs: docs/methods/views.md. The augmentations of BYOL (Grill et al. 2020, App. B, Table 6), SimCLR
(Chen et al. 2020, App. A) and VINN (Pari et al. 2021) as batched tensor ops, no per-image loops. Every
function takes ``x`` (B, C, H, W), uint8 or float in pixel scale [0, 255], with C = 3 * stack (RGB
frames, oldest first) for the colour ops: one sample's frames get the same random parameters. Colour
ops, blur, solarize and flip keep the dtype (uint8 results rounded to nearest); ``inception_crop``
resamples and returns float32. ``augment.get`` / ``augment.build`` hold the name table; a
``ViewPipeline`` applies named steps, each to a random subset of the batch.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from visrep.errors import ConfigError

GRAY_WEIGHTS = (0.299, 0.587, 0.114)  # ITU-R BT.601 luma, as PIL's convert("L"); they sum to 1


# ---------------------------------------------------------------- helpers
def _uniform(shape: tuple[int, ...], low: float, high: float, x: Tensor,
             generator: torch.Generator | None) -> Tensor:
    """float32 U[low, high) of ``shape`` on x.device (drawn on the generator's device)."""
    device = generator.device if generator is not None else x.device
    return (torch.rand(shape, generator=generator, device=device) * (high - low) + low).to(x.device)


def _frames(x: Tensor) -> Tensor:
    """(B, 3*S, H, W) -> float32 (B, S, 3, H, W) view of the RGB frames of each stack."""
    b, c, h, w = x.shape
    assert c % 3 == 0, f"colour augmentations need RGB stacks (channels a multiple of 3), got {c}"
    return x.float().view(b, c // 3, 3, h, w)


def _like(frames: Tensor, x: Tensor) -> Tensor:
    """float frames (B, S, 3, H, W) back to x's shape and dtype: clamped to [0, 255], uint8 rounded."""
    out = frames.clamp(0.0, 255.0).reshape(x.shape)
    return out.round().to(x.dtype) if not x.is_floating_point() else out.to(x.dtype)


def _luma(frames: Tensor) -> Tensor:
    """(..., 3, H, W) -> (..., 1, H, W): 0.299 R + 0.587 G + 0.114 B."""
    r, g, b = frames.unbind(-3)
    return (GRAY_WEIGHTS[0] * r + GRAY_WEIGHTS[1] * g + GRAY_WEIGHTS[2] * b).unsqueeze(-3)


def _per_sample(factor: Tensor) -> Tensor:
    """(B,) -> (B, 1, 1, 1, 1): one value for every frame, channel and pixel of a sample."""
    return factor.view(-1, 1, 1, 1, 1)


# ---------------------------------------------------------------- colour (deterministic given factors)
def adjust_brightness(frames: Tensor, factor: Tensor) -> Tensor:
    """x * factor, clamped (torchvision ``adjust_brightness``). frames (B, S, 3, H, W) float; factor (B,)."""
    return (frames * _per_sample(factor)).clamp_(0.0, 255.0)


def adjust_contrast(frames: Tensor, factor: Tensor) -> Tensor:
    """Blend each frame with its mean grey level: factor * x + (1 - factor) * mean(luma), clamped."""
    mean = _luma(frames).mean(dim=(-3, -2, -1), keepdim=True)
    f = _per_sample(factor)
    return (f * frames + (1.0 - f) * mean).clamp_(0.0, 255.0)


def adjust_saturation(frames: Tensor, factor: Tensor) -> Tensor:
    """Blend each pixel with its grey level: factor * x + (1 - factor) * luma, clamped."""
    f = _per_sample(factor)
    return (f * frames + (1.0 - f) * _luma(frames)).clamp_(0.0, 255.0)


def adjust_hue(frames: Tensor, shift: Tensor) -> Tensor:
    """Rotate the hue by ``shift`` turns (B,) in [-0.5, 0.5] through HSV (torchvision ``adjust_hue``)."""
    hsv = _rgb_to_hsv(frames / 255.0)
    hue = (hsv[..., 0, :, :] + shift.view(-1, 1, 1, 1)) % 1.0
    return _hsv_to_rgb(torch.stack([hue, hsv[..., 1, :, :], hsv[..., 2, :, :]], dim=-3)) * 255.0


def _rgb_to_hsv(rgb: Tensor) -> Tensor:
    """(..., 3, H, W) in [0, 1] -> (..., 3, H, W) hue in [0, 1) turns, saturation, value."""
    r, g, b = rgb.unbind(-3)
    maxc, minc = rgb.amax(dim=-3), rgb.amin(dim=-3)
    grey = maxc == minc
    chroma = maxc - minc
    saturation = chroma / torch.where(grey, torch.ones_like(maxc), maxc)
    divisor = torch.where(grey, torch.ones_like(chroma), chroma)
    rc, gc, bc = (maxc - r) / divisor, (maxc - g) / divisor, (maxc - b) / divisor
    hr = (maxc == r) * (bc - gc)
    hg = ((maxc == g) & (maxc != r)) * (2.0 + rc - bc)
    hb = ((maxc != g) & (maxc != r)) * (4.0 + gc - rc)
    hue = ((hr + hg + hb) / 6.0 + 1.0) % 1.0
    return torch.stack([hue, saturation, maxc], dim=-3)


def _hsv_to_rgb(hsv: Tensor) -> Tensor:
    """Inverse of ``_rgb_to_hsv``: the six sectors of the hue circle selected by a one-hot mask."""
    h, s, v = hsv.unbind(-3)
    sector = torch.floor(h * 6.0)
    f = h * 6.0 - sector
    sector = sector.to(torch.int64) % 6
    p = (v * (1.0 - s)).clamp(0.0, 1.0)
    q = (v * (1.0 - s * f)).clamp(0.0, 1.0)
    t = (v * (1.0 - s * (1.0 - f))).clamp(0.0, 1.0)
    mask = (sector.unsqueeze(-3) == torch.arange(6, device=h.device).view(6, 1, 1)).to(h.dtype)
    red = torch.stack([v, q, p, p, t, v], dim=-3)
    green = torch.stack([t, v, v, q, p, p], dim=-3)
    blue = torch.stack([p, p, t, v, v, q], dim=-3)
    return torch.stack([(mask * c).sum(dim=-3) for c in (red, green, blue)], dim=-3)


# ---------------------------------------------------------------- colour (random)
def color_jitter(x: Tensor, brightness: float = 0.4, contrast: float = 0.4, saturation: float = 0.2,
                 hue: float = 0.1, generator: torch.Generator | None = None) -> Tensor:
    """Random brightness, contrast, saturation and hue (BYOL / SimCLR colour jitter, defaults BYOL's).

    Per sample: factors U[max(0, 1 - s), 1 + s] for the first three, a hue shift U[-hue, hue] turns;
    every RGB frame of a stack gets the same four. Applied in this fixed order (torchvision draws a
    random order per image), in float with a clamp after each op, rounded once at the end for uint8.
    (B, 3*S, H, W) -> same shape and dtype.
    """
    assert 0.0 <= hue <= 0.5, f"hue={hue} must be in [0, 0.5] turns"
    b = x.shape[0]
    frames = _frames(x)
    for strength, adjust in ((brightness, adjust_brightness), (contrast, adjust_contrast),
                             (saturation, adjust_saturation)):
        if strength > 0:
            frames = adjust(frames, _uniform((b,), max(0.0, 1.0 - strength), 1.0 + strength, x, generator))
    if hue > 0:
        frames = adjust_hue(frames, _uniform((b,), -hue, hue, x, generator))
    return _like(frames, x)


def grayscale(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Each RGB frame to its luma (0.299 R + 0.587 G + 0.114 B) repeated on 3 channels (BYOL/SimCLR
    random grayscale with the pipeline's ``p``). (B, 3*S, H, W) -> same shape and dtype."""
    frames = _frames(x)
    return _like(_luma(frames).expand_as(frames), x)


def solarize(x: Tensor, threshold: float = 128.0, generator: torch.Generator | None = None) -> Tensor:
    """Pixels >= ``threshold`` become 255 - x (BYOL solarization). Same shape and dtype, exact."""
    return torch.where(x >= threshold, 255 - x, x)


def horizontal_flip(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Mirror left-right (every frame of the stack alike; the pipeline's ``p`` makes it random). Exact."""
    return x.flip(-1)


def gaussian_blur(x: Tensor, sigma: tuple[float, float] = (0.1, 2.0), kernel_size: int = 0,
                  generator: torch.Generator | None = None) -> Tensor:
    """Gaussian blur, sigma U[sigma] per sample, the same for every channel of it (BYOL / SimCLR).

    ``kernel_size`` (odd) 0: about 10 % of the image side, as BYOL's 23 for 224 pixels (at least 3).
    Separable: one depthwise conv along each axis with reflect padding, each sample its own kernel.
    (B, C, H, W) -> same shape and dtype (uint8 rounded).
    """
    b, c, h, w = x.shape
    k = kernel_size or max(3, int(0.1 * min(h, w)) // 2 * 2 + 1)
    assert k % 2 == 1 and k // 2 < min(h, w), f"kernel_size={k} must be odd and below the image side"
    low, high = sigma
    assert 0 < low <= high, f"sigma={sigma} must be 0 < low <= high"
    std = _uniform((b,), low, high, x, generator)
    offsets = torch.arange(k, device=x.device, dtype=torch.float32) - k // 2
    kernel = torch.exp(-offsets.pow(2)[None] / (2.0 * std.pow(2)[:, None]))  # (B, k)
    kernel = (kernel / kernel.sum(dim=1, keepdim=True)).repeat_interleave(c, dim=0)  # (B*C, k)
    planes = F.pad(x.float().reshape(1, b * c, h, w), (k // 2,) * 4, mode="reflect")
    planes = F.conv2d(planes, kernel.view(b * c, 1, k, 1), groups=b * c)  # along H
    planes = F.conv2d(planes, kernel.view(b * c, 1, 1, k), groups=b * c)  # along W
    out = planes.view(b, c, h, w)
    return out.round().clamp_(0, 255).to(x.dtype) if not x.is_floating_point() else out.to(x.dtype)


# ---------------------------------------------------------------- geometric
def inception_crop(x: Tensor, size: int | tuple[int, int], scale: tuple[float, float] = (0.08, 1.0),
                   ratio: tuple[float, float] = (3 / 4, 4 / 3),
                   generator: torch.Generator | None = None) -> Tensor:
    """Random resized crop of BYOL / SimCLR (Szegedy et al. 2015): a window of area U[scale] x H*W and
    aspect ratio log-uniform in ``ratio``, at a uniform position, resized to ``size`` (bilinear).

    The shape-changing crop: (B, C, H, W) -> float32 (B, C, size_h, size_w); build the encoder for the
    view's shape (``ViewPipeline.output_shape``). Batched: a window wider or taller than the image is
    clamped to it (torchvision re-draws up to 10 times, then falls back to a centre crop); no
    antialiasing. ``augment.random_resized_crop`` is RAD's square, same-size form.
    """
    b, _, h, w = x.shape
    out_h, out_w = (size, size) if isinstance(size, int) else size
    assert 0 < scale[0] <= scale[1] <= 1.0, f"scale={scale} must be 0 < low <= high <= 1"
    area = _uniform((b,), scale[0], scale[1], x, generator) * (h * w)
    aspect = torch.exp(_uniform((b,), math.log(ratio[0]), math.log(ratio[1]), x, generator))
    crop_w = torch.sqrt(area * aspect).clamp(1.0, w)
    crop_h = torch.sqrt(area / aspect).clamp(1.0, h)
    left = _uniform((b,), 0.0, 1.0, x, generator) * (w - crop_w)
    top = _uniform((b,), 0.0, 1.0, x, generator) * (h - crop_h)
    # affine_grid maps output [-1, 1] onto the window's pixel edges (align_corners=False)
    theta = torch.zeros(b, 2, 3, device=x.device)
    theta[:, 0, 0] = crop_w / w
    theta[:, 0, 2] = (2 * left + crop_w) / w - 1
    theta[:, 1, 1] = crop_h / h
    theta[:, 1, 2] = (2 * top + crop_h) / h - 1
    grid = F.affine_grid(theta, [b, 1, out_h, out_w], align_corners=False)
    return F.grid_sample(x.float(), grid, mode="bilinear", padding_mode="border", align_corners=False)


# ---------------------------------------------------------------- pipelines
@dataclass(frozen=True)
class ViewStep:
    """One named augmentation (``augment.get`` name + options), applied to each sample with prob. p."""

    name: str
    p: float = 1.0
    options: Mapping[str, Any] = field(default_factory=dict)


class ViewPipeline:
    """One view: steps applied in order, each to a random subset of the batch (the samples whose coin
    came up, one index_copy back: no per-image loop). A step that changes the shape needs p = 1.

    ``ViewPipeline([ViewStep("inception_crop", options={"size": 64}), ViewStep("flip", 0.5)])(x, g)``.
    """

    def __init__(self, steps: Sequence[ViewStep], lookup=None):
        """``lookup(name, **options)`` builds a step's function: this module's ``get`` (its view functions)
        unless given, e.g. ``augment.get`` for a pipeline that also names the RL augmentations."""
        self.steps = tuple(steps)
        for step in self.steps:
            if not 0.0 <= step.p <= 1.0:
                raise ConfigError(f"view step '{step.name}': p={step.p} must be in [0, 1]")
        self.fns = [(lookup or get)(step.name, **dict(step.options)) for step in self.steps]

    def __call__(self, x: Tensor, generator: torch.Generator | None = None) -> Tensor:
        for step, fn in zip(self.steps, self.fns):
            x = _apply(step, fn, x, generator)
        return x

    def output_shape(self, obs_shape: Sequence[int]) -> tuple[int, ...]:
        """The (C, H, W) a view of ``obs_shape`` inputs has: build the encoder for this shape."""
        probe = torch.zeros((2, *obs_shape), dtype=torch.uint8)
        return tuple(self(probe, torch.Generator().manual_seed(0)).shape[1:])

    def __repr__(self) -> str:
        return f"ViewPipeline({', '.join(f'{s.name}(p={s.p})' for s in self.steps)})"


def _apply(step: ViewStep, fn, x: Tensor, generator: torch.Generator | None) -> Tensor:
    if step.p >= 1.0:
        return fn(x, generator=generator)
    chosen = (_uniform((x.shape[0],), 0.0, 1.0, x, generator) < step.p).nonzero().squeeze(1)
    if chosen.numel() == 0:
        return x
    out = fn(x.index_select(0, chosen), generator=generator)
    if out.shape[1:] != x.shape[1:]:
        raise ConfigError(
            f"view step '{step.name}' changes the shape {tuple(x.shape[1:])} -> {tuple(out.shape[1:])}; "
            f"give it p=1 (only whole batches can change shape)")
    return x.to(out.dtype).index_copy(0, chosen, out)


def two_views(x: Tensor, first: ViewPipeline, second: ViewPipeline | None = None,
              generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """Two differently augmented views of each image of ``x``: ``first(x)`` and ``second(x)`` (the same
    pipeline again when None), with independent random draws. Row i of both comes from image i."""
    return first(x, generator), (second or first)(x, generator)


def byol_views(size: int | tuple[int, int]) -> tuple[ViewPipeline, ViewPipeline]:
    """BYOL's two view pipelines (Grill et al. 2020, Table 6), to ``size`` pixels: crop, flip 0.5,
    colour jitter 0.8 (0.4, 0.4, 0.2, 0.1), grayscale 0.2, blur 1.0 / 0.1, solarize 0 / 0.2."""

    def view(blur: float, solarize_p: float) -> ViewPipeline:
        return ViewPipeline([
            ViewStep("inception_crop", options={"size": size}),
            ViewStep("flip", 0.5),
            ViewStep("color_jitter", 0.8),
            ViewStep("grayscale", 0.2),
            ViewStep("gaussian_blur", blur),
            ViewStep("solarize", solarize_p),
        ])

    return view(1.0, 0.0), view(0.1, 0.2)


def vinn_view(size: int | tuple[int, int]) -> ViewPipeline:
    """VINN's view pipeline (Pari et al. 2021, representation_models/{BYOL,SimCLR,VICReg}.py), to
    ``size`` pixels; both views of its three objectives draw from it: crop of area U[0.6, 1] (aspect
    3/4..4/3), colour jitter 0.3 with (0.8, 0.8, 0.8, 0.2), grayscale 0.2, blur 0.2 (3x3, sigma
    U[1, 2]). No flip, no solarize. VINN's ImageNet Normalize is left out: the encoder's /255 is the
    one normalisation, so the policy stage sees inputs scaled the same way (docs/methods/ssl.md)."""
    return ViewPipeline([
        ViewStep("inception_crop", options={"size": size, "scale": (0.6, 1.0)}),
        ViewStep("color_jitter", 0.3, {"brightness": 0.8, "contrast": 0.8, "saturation": 0.8, "hue": 0.2}),
        ViewStep("grayscale", 0.2),
        ViewStep("gaussian_blur", 0.2, {"sigma": (1.0, 2.0), "kernel_size": 3}),
    ])


def check_encoder_accepts(encoder: torch.nn.Module, view_shape: Sequence[int]) -> None:
    """Raise a one-line ConfigError when ``encoder`` cannot read views of ``view_shape`` (C, H, W)."""
    device = next(iter(encoder.parameters()), torch.empty(0)).device
    probe = torch.zeros((2, *view_shape), dtype=torch.uint8, device=device)
    training = encoder.training
    try:
        with torch.no_grad():
            encoder.eval()(probe)  # eval: a probe must not move BatchNorm statistics
    except (RuntimeError, AssertionError, ValueError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(
            f"the encoder does not accept views of shape {tuple(view_shape)} ({first}); build it for the "
            f"view's shape (ViewPipeline.output_shape) or crop to the size it was built for") from None
    finally:
        encoder.train(training)


def _none(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    return x


# the view functions a ViewPipeline names (augment.AUGMENTATIONS lists them too, beside the RL ones)
VIEW_FUNCTIONS = {"none": _none, "flip": horizontal_flip, "grayscale": grayscale, "color_jitter": color_jitter,
                  "gaussian_blur": gaussian_blur, "solarize": solarize, "inception_crop": inception_crop}


def bound(name: str, table: Mapping[str, Any], kwargs: Mapping[str, Any]):
    """``table[name]`` with ``kwargs`` bound, checked at once: an unknown name or a bad or missing keyword
    raises ``ConfigError`` naming the choices or the function's parameters (``augment.get`` uses it too)."""
    import functools
    import inspect

    from visrep.errors import close_match_hint

    if name not in table:
        raise ConfigError(f"unknown augmentation '{name}'{close_match_hint(name, table)}; choose one of: "
                          f"{', '.join(table)}")
    fn = table[name]
    signature = inspect.signature(fn)
    try:
        signature.bind(None, **kwargs)
    except TypeError as err:
        params = ", ".join(p for p in signature.parameters if p != "x")
        raise ConfigError(f"augmentation '{name}': {err}; its parameters: {params}") from None
    return functools.partial(fn, **kwargs) if kwargs else fn


def get(name: str, **kwargs):
    """The view function ``name`` with ``kwargs`` bound (``VIEW_FUNCTIONS``)."""
    return bound(name, VIEW_FUNCTIONS, kwargs)
