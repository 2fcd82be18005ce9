"""Image augmentations as pure tensor functions (docs/methods/augment.md).

Every function takes ``x`` (B, C, H, W), uint8 or float in pixel scale [0, 255], draws its
randomness per sample (optionally from ``generator``, which may live on another device than ``x``)
and returns pixel scale: shifts, crops and translations are exact index copies and keep the
dtype; resampling, convolution and blending return float32. ``get(name, **kwargs)`` is the name
table agents use.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from visrep.config import ConfigError
from visrep.views import bound, color_jitter, gaussian_blur, grayscale, horizontal_flip, inception_crop, solarize


# ---------------------------------------------------------------- randomness helpers
def _randint(low: int, high: int, n: int, x: Tensor, generator: torch.Generator | None) -> Tensor:
    """(n,) int64 uniform on [low, high] inclusive, on x.device (drawn on the generator's)."""
    device = generator.device if generator is not None else x.device
    return torch.randint(low, high + 1, (n,), generator=generator, device=device).to(x.device)


def _rand(shape: tuple[int, ...], x: Tensor, generator: torch.Generator | None,
          normal: bool = False) -> Tensor:
    """float32 U[0, 1) (or N(0, 1) if normal) of ``shape`` on x.device."""
    device = generator.device if generator is not None else x.device
    draw = torch.randn if normal else torch.rand
    return draw(shape, generator=generator, device=device).to(x.device)


def _window(x: Tensor, top: Tensor, left: Tensor, out_h: int, out_w: int,
            channels_last: bool = False) -> Tensor:
    """Per-sample (out_h, out_w) window of x at (top[b], left[b]); out-of-range rows/cols repeat the
    border (= replicate padding). One gather over the flattened image: exact, dtype kept.

    x: (B, C, H, W); top, left: (B,) int64 (may be negative). Returns (B, C, out_h, out_w), in
    channels_last memory format if asked: the gather then writes that layout directly, which costs
    about what the NCHW gather does and saves the separate layout copy (~3 of ~11 ms at 256x9x84x84).
    """
    b, c, h, w = x.shape
    rows = (top[:, None] + torch.arange(out_h, device=x.device)).clamp_(0, h - 1)
    cols = (left[:, None] + torch.arange(out_w, device=x.device)).clamp_(0, w - 1)
    index = (rows[:, :, None] * w + cols[:, None, :]).view(b, 1, out_h * out_w).expand(b, c, -1)
    source = x.reshape(b, c, h * w)
    if not channels_last:
        return source.gather(2, index).view(b, c, out_h, out_w)
    out = torch.empty((b, c, out_h, out_w), dtype=x.dtype, device=x.device, memory_format=torch.channels_last)
    # the (B, H*W, C) storage seen as (B, C, H*W): the gather's output strides are the layout
    torch.gather(source, 2, index, out=out.permute(0, 2, 3, 1).view(b, out_h * out_w, c).transpose(1, 2))
    return out


# ---------------------------------------------------------------- geometric
def none(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """No augmentation: returns ``x`` itself."""
    return x


def shift_offsets(x: Tensor, pad: int, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """The DrQ shift's per-sample offsets: (top, left), each (B,) int64 uniform on [-pad, pad]."""
    b = x.shape[0]
    return _randint(-pad, pad, b, x, generator), _randint(-pad, pad, b, x, generator)


def shift_window(x: Tensor, top: Tensor, left: Tensor, channels_last: bool = False) -> Tensor:
    """x (B, C, H, W) shifted by (top[b], left[b]) with replicate borders: same shape and dtype, exact."""
    return _window(x, top, left, x.shape[2], x.shape[3], channels_last)


def random_shift(x: Tensor, pad: int = 4, generator: torch.Generator | None = None,
                 channels_last: bool = False, dtype: torch.dtype | None = None) -> Tensor:
    """DrQ random shift (Kostrikov et al. 2020, Sec. 3.1): replicate-pad by ``pad``, crop back to
    H x W at a random integer offset per sample. (B, C, H, W) -> (B, C, H, W), same dtype, exact.

    For the encoders that read it: ``channels_last`` returns that memory format and ``dtype`` casts
    (exact for pixel values in bf16 / float), the same values either way. Agents reach the compiled
    bf16 channels_last pass through ``visrep.accel.InputPath.shift`` (the same draws and values).
    """
    top, left = shift_offsets(x, pad, generator)
    out = shift_window(x, top, left, channels_last)
    return out if dtype is None else out.to(dtype)


def random_crop(x: Tensor, size: int, generator: torch.Generator | None = None) -> Tensor:
    """RAD random crop (Laskin et al. 2020): a random size x size window per sample.

    (B, C, H, W) -> (B, C, size, size), same dtype. The imitation study crops >= 76 of 84.
    """
    b, _, h, w = x.shape
    assert 0 < size <= min(h, w), f"crop size {size} must be in [1, {min(h, w)}]"
    top = _randint(0, h - size, b, x, generator)
    left = _randint(0, w - size, b, x, generator)
    return _window(x, top, left, size, size)


def random_resized_crop(x: Tensor, min_size: int,
                        generator: torch.Generator | None = None) -> Tensor:
    """Crop a random s x s window, s uniform in [min_size, min(H, W)], and resize it back to H x W
    (bilinear): RAD crop for agents with a fixed input shape (imitation study "crop+resize").

    (B, C, H, W) -> (B, C, H, W) float32 pixel scale. s = H, W gives x back (up to float rounding).
    """
    b, _, h, w = x.shape
    assert 0 < min_size <= min(h, w), f"min_size {min_size} must be in [1, {min(h, w)}]"
    size = _randint(min_size, min(h, w), b, x, generator).float()
    top = (_rand((b,), x, generator) * (h - size + 1)).floor()
    left = (_rand((b,), x, generator) * (w - size + 1)).floor()
    # affine_grid maps output [-1, 1] onto the window's pixel edges (align_corners=False)
    theta = torch.zeros(b, 2, 3, device=x.device)
    theta[:, 0, 0] = size / w
    theta[:, 0, 2] = (2 * left + size) / w - 1
    theta[:, 1, 1] = size / h
    theta[:, 1, 2] = (2 * top + size) / h - 1
    grid = F.affine_grid(theta, [b, 1, h, w], align_corners=False)
    return F.grid_sample(x.float(), grid, mode="bilinear", padding_mode="border",
                         align_corners=False)


def translate(x: Tensor, max_frac: float = 0.2, generator: torch.Generator | None = None) -> Tensor:
    """Move each image by a random integer offset of at most ``max_frac`` of its size inside a zero
    canvas of the same size; content moved out is lost (imitation study, "translate <= 20%";
    RAD translate without the larger canvas). (B, C, H, W) -> same shape and dtype, exact.
    """
    b, c, h, w = x.shape
    max_dy, max_dx = int(max_frac * h), int(max_frac * w)
    dy = _randint(-max_dy, max_dy, b, x, generator)
    dx = _randint(-max_dx, max_dx, b, x, generator)
    rows = torch.arange(h, device=x.device)[None] - dy[:, None]  # (B, H) source row of each row
    cols = torch.arange(w, device=x.device)[None] - dx[:, None]  # (B, W)
    inside = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
    # sources outside the image point at one appended zero pixel: a single exact gather
    index = torch.where(inside, rows[:, :, None] * w + cols[:, None, :], h * w).view(b, 1, h * w)
    flat = F.pad(x.reshape(b, c, h * w), (0, 1))
    return flat.gather(2, index.expand(b, c, -1)).view(b, c, h, w)


# ---------------------------------------------------------------- appearance
def random_conv(x: Tensor, frame_channels: int = 3,
                generator: torch.Generator | None = None) -> Tensor:
    """Random convolution (Lee et al. 2020), as in SVEA's code (Hansen et al. 2021).

    One random 3x3 kernel (frame_channels -> frame_channels, weights ~ N(0, 1)) per sample, applied
    to every frame of its stack with replicate padding on x / 255; the output is squashed back into
    pixel scale by 255 * sigmoid (SVEA ``random_conv``). (B, C, H, W) -> (B, C, H, W) float32.
    """
    return random_conv_with(x, random_conv_kernels(x, frame_channels, generator), frame_channels)


def random_conv_kernels(x: Tensor, frame_channels: int = 3,
                        generator: torch.Generator | None = None) -> Tensor:
    """``random_conv``'s draw: one N(0, 1) 3x3 kernel per sample, (B * k, k, 3, 3) float32, with the
    x / 255 folded in (the conv is linear: conv(x / 255, W) = conv(x, W / 255))."""
    b, c = x.shape[:2]
    k = frame_channels
    assert c % k == 0, f"random_conv needs channels ({c}) to be a multiple of frame_channels ({k})"
    return _rand((b * k, k, 3, 3), x, generator, normal=True) / 255.0


def random_conv_with(x: Tensor, weight: Tensor, frame_channels: int = 3) -> Tensor:
    """``random_conv`` with the kernels given (``random_conv_kernels``): 255 * sigmoid(conv), float32."""
    b, c, h, w = x.shape
    k = frame_channels
    frames = c // k
    # frames become the batch and samples the conv groups: sample i's kernel sees only its frames
    stacked = x.reshape(b, frames, k, h, w).transpose(0, 1).reshape(frames, b * k, h, w).float()
    out = F.conv2d(F.pad(stacked, (1, 1, 1, 1), mode="replicate"), weight, groups=b).sigmoid_()
    return out.reshape(frames, b, k, h, w).transpose(0, 1).reshape(b, c, h, w).mul_(255.0)


def overlay(x: Tensor, alpha: float = 0.5, textures: Tensor | None = None,
            generator: torch.Generator | None = None) -> Tensor:
    """Random overlay (SVEA, Hansen et al. 2021, Sec. 5): (1 - alpha) * x + alpha * texture.

    One texture per sample, the same for every RGB frame of its stack: drawn from ``textures``
    (N, 3, h, w) uint8 (resized to H x W if needed, e.g. from ``load_texture_folder``) or generated
    procedurally (``procedural_textures``; SVEA used Places365, which cannot be downloaded here).
    (B, C, H, W) -> (B, C, H, W) float32 pixel scale.
    """
    b, c, h, w = x.shape
    assert c % 3 == 0, f"overlay needs RGB stacks (channels a multiple of 3), got {c}"
    if textures is None:
        texture = procedural_textures(b, (h, w), generator=generator, device=x.device).float()
    else:
        assert textures.ndim == 4 and textures.shape[1] == 3, (
            f"textures must be (N, 3, h, w), got {tuple(textures.shape)}")
        index = _randint(0, textures.shape[0] - 1, b, textures, generator)
        texture = textures[index].to(x.device).float()
        if texture.shape[-2:] != (h, w):
            texture = F.interpolate(texture, size=(h, w), mode="bilinear", align_corners=False)
    # lerp: x + alpha * (texture - x) = (1 - alpha) * x + alpha * texture, in place on the copy
    frames = x.float().view(b, c // 3, 3, h, w)
    return frames.lerp_(texture[:, None].expand_as(frames), alpha).view(b, c, h, w)


def procedural_textures(n: int, size: tuple[int, int], generator: torch.Generator | None = None,
                        device: torch.device | str | None = None) -> Tensor:
    """n random RGB textures, uint8 (n, 3, H, W): smooth colour noise, coloured stripes at a random
    angle and frequency, or checkerboards of random cell size, about a third each (seedable).
    """
    h, w = size
    ref = torch.empty(0, device=device)
    kind = _randint(0, 2, n, ref, generator)
    out = torch.empty(n, 3, h, w, device=ref.device)
    for k, make in enumerate((_smooth_noise, _stripes, _checkerboard)):
        chosen = (kind == k).nonzero().flatten()
        if chosen.numel():
            out[chosen] = make(int(chosen.numel()), h, w, ref, generator)
    return (out.clamp(0, 1) * 255).round().to(torch.uint8)


def _smooth_noise(n: int, h: int, w: int, ref: Tensor, generator: torch.Generator | None) -> Tensor:
    """Two octaves of bicubically upsampled uniform colour noise, (n, 3, h, w) in [0, 1]."""
    coarse = F.interpolate(_rand((n, 3, 4, 4), ref, generator), (h, w), mode="bicubic")
    fine = F.interpolate(_rand((n, 3, 16, 16), ref, generator), (h, w), mode="bicubic")
    return 0.65 * coarse + 0.35 * fine


def _two_colours(pattern: Tensor, ref: Tensor, generator: torch.Generator | None) -> Tensor:
    """Blend two random colours by a (n, h, w) pattern in [0, 1] -> (n, 3, h, w)."""
    n = pattern.shape[0]
    c0, c1 = _rand((n, 3, 1, 1), ref, generator), _rand((n, 3, 1, 1), ref, generator)
    return c0 + (c1 - c0) * pattern[:, None]


def _grid(h: int, w: int, ref: Tensor) -> tuple[Tensor, Tensor]:
    ys = torch.arange(h, device=ref.device, dtype=torch.float32)
    xs = torch.arange(w, device=ref.device, dtype=torch.float32)
    return torch.meshgrid(ys, xs, indexing="ij")


def _stripes(n: int, h: int, w: int, ref: Tensor, generator: torch.Generator | None) -> Tensor:
    """Sinusoidal stripes: angle U[0, pi), 2-12 cycles per image, random phase and colours."""
    y, x = _grid(h, w, ref)
    angle, cycles, phase = (_rand((n, 1, 1), ref, generator) for _ in range(3))
    angle, cycles, phase = angle * math.pi, 2 + 10 * cycles, phase * 2 * math.pi
    along = (x * torch.cos(angle) + y * torch.sin(angle)) / max(h, w)
    return _two_colours(0.5 + 0.5 * torch.sin(2 * math.pi * cycles * along + phase), ref, generator)


def _checkerboard(n: int, h: int, w: int, ref: Tensor, generator: torch.Generator | None) -> Tensor:
    """Axis-aligned checkerboards with cells of 4-20 pixels, random offset and colours."""
    y, x = _grid(h, w, ref)
    cell = _randint(4, 20, n, ref, generator).float()[:, None, None]
    shift = _rand((n, 2, 1, 1), ref, generator) * cell[:, None]
    pattern = (torch.floor((y + shift[:, 0]) / cell) + torch.floor((x + shift[:, 1]) / cell)) % 2
    return _two_colours(pattern, ref, generator)


def load_texture_folder(path: str | Path, size: int | tuple[int, int]) -> Tensor:
    """Read every .png / .jpg / .jpeg image of a folder (sorted) as uint8 (N, 3, H, W) resized to
    ``size`` (antialiased bilinear), e.g. a local copy of Places365 images for ``overlay``.
    """
    import imageio.v3 as iio

    root = Path(path)
    if not root.is_dir():
        raise FileNotFoundError(f"texture folder not found: {root}")
    files = sorted(p for p in root.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    if not files:
        raise ValueError(f"no .png/.jpg/.jpeg images in texture folder {root}")
    hw = (size, size) if isinstance(size, int) else tuple(size)
    images = [_image_tensor(np.asarray(iio.imread(f)), hw) for f in files]
    return torch.cat(images).round().clamp(0, 255).to(torch.uint8)


def _image_tensor(image: np.ndarray, size: tuple[int, int]) -> Tensor:
    """(h, w), (h, w, 1|3|4) integer image -> float (1, 3, H, W) in pixel scale, alpha dropped."""
    if image.ndim == 2:
        image = image[..., None]
    image = np.repeat(image, 3, axis=-1) if image.shape[-1] == 1 else image[..., :3]
    scale = 255.0 / np.iinfo(image.dtype).max if np.issubdtype(image.dtype, np.integer) else 255.0
    pixels = np.ascontiguousarray(image, dtype=np.float32) * scale
    t = torch.from_numpy(pixels).permute(2, 0, 1)[None]
    return F.interpolate(t, size=size, mode="bilinear", align_corners=False, antialias=True)


# ---------------------------------------------------------------- name table
AUGMENTATIONS: dict[str, Callable[..., Tensor]] = {
    "none": none,
    "shift": random_shift,
    "crop": random_crop,
    "resized_crop": random_resized_crop,
    "translate": translate,
    "conv": random_conv,
    "overlay": overlay,
    # views for self-supervised objectives (visrep.views, docs/methods/views.md)
    "flip": horizontal_flip,
    "grayscale": grayscale,
    "color_jitter": color_jitter,
    "gaussian_blur": gaussian_blur,
    "solarize": solarize,
    "inception_crop": inception_crop,
}
# the augmentations that keep (B, C, H, W): what an RL agent and CURL may name
SHAPE_KEEPING = ("none", "shift", "resized_crop", "translate", "conv", "overlay")


def get(name: str, **kwargs) -> Callable[[Tensor], Tensor]:
    """The augmentation ``name`` with ``kwargs`` bound: ``get("shift", pad=4)(x)``.

    Unknown names and bad or missing keyword arguments raise ``ConfigError`` at once.
    """
    return bound(name, AUGMENTATIONS, kwargs)


def build(name: str, pad: int = 4, channels_last: bool = False, dtype: torch.dtype | None = None,
          **options) -> Callable[..., Tensor]:
    """The one augmentation builder: agents' and objectives' augmentations, ``fn(x, generator=None)``.

    shift: DrQ's pad-and-crop by ``pad`` pixels, written in the layout (``channels_last``) and dtype
    (``dtype``, e.g. bf16) the encoder reads; resized_crop: RAD's crop of at least H - 2 * pad pixels,
    resized back (its size follows the input); any other name: ``get(name, **options)`` (a view
    augmentation of ``visrep.views`` included). Unknown names and bad options raise ``ConfigError``.
    """
    if name == "shift":
        return get("shift", pad=pad, channels_last=channels_last, dtype=dtype, **options)
    if name == "resized_crop":
        if options:
            raise ConfigError(f"augmentation 'resized_crop' takes its size from pad={pad}, not from "
                              f"{', '.join(options)}; name inception_crop for other crops")

        def rad_crop(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
            return random_resized_crop(x, min_size=x.shape[-1] - 2 * pad, generator=generator)

        return rad_crop
    return get(name, **options)
