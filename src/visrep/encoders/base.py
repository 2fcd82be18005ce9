"""The Encoder contract (docs/methods/encoders.md): pixels -> trunk -> head -> z (B, repr_dim).

Shared pieces: the head builder, weight initialisers (orthogonal Linear, delta-orthogonal conv as in
SAC-AE), and loading trunk weights from a local safetensors / torch file (no downloads).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn


def compute_dtype(device_type: str, default: torch.dtype) -> torch.dtype:
    """The autocast dtype when autocast is on for ``device_type``, else ``default``."""
    return torch.get_autocast_dtype(device_type) if torch.is_autocast_enabled(device_type) else default


class MapLinear(nn.Linear):
    """``nn.Linear`` on a flattened (C, H, W) feature map that also takes the 4-d map itself.

    With ``map_shape`` = (C, H, W) the weight is *stored* with its input dimension in (H, W, C)
    order, the order a channels_last map lies in memory: ``forward(map)`` on a channels_last map
    is one plain Linear on a free view of it (no copy of the map, none of the weight beyond
    autocast's cast, and its gradient comes back channels_last). Its meaning is unchanged: the
    product equals ``Linear(map.flatten(1))`` with the NCHW-flatten weight, which the flat (2-d or
    NCHW) path builds by one cast-and-permute copy per call, and which is what ``state_dict``
    writes and ``load_state_dict`` reads (checkpoints and weight files are independent of the
    storage order). Adam moments follow the stored order. Without ``map_shape`` it is a Linear.
    """

    def __init__(self, in_features: int, out_features: int, map_shape: tuple[int, int, int] | None = None,
                 bias: bool = True, device=None, dtype=None):
        super().__init__(in_features, out_features, bias, device=device, dtype=dtype)
        if map_shape is not None:
            map_shape = tuple(int(d) for d in map_shape)
            assert len(map_shape) == 3 and map_shape[0] * map_shape[1] * map_shape[2] == in_features, (
                f"map_shape {map_shape} does not flatten to in_features={in_features}")
        self.map_shape = map_shape

    # the stored (O, H*W*C) order <-> the meaning's (O, C*H*W) order
    def to_flat_order(self, weight: Tensor, dtype: torch.dtype | None = None) -> Tensor:
        """(O, H*W*C) stored weight -> (O, C*H*W) NCHW-flatten weight, cast to ``dtype`` in the same copy."""
        c, h, w = self.map_shape
        out = torch.empty((weight.shape[0], c, h, w), dtype=dtype or weight.dtype, device=weight.device)
        return out.copy_(weight.view(-1, h, w, c).permute(0, 3, 1, 2)).view(weight.shape[0], -1)

    def to_map_order(self, weight: Tensor) -> Tensor:
        """(O, C*H*W) NCHW-flatten weight -> (O, H*W*C) stored order."""
        c, h, w = self.map_shape
        return weight.reshape(-1, c, h, w).permute(0, 2, 3, 1).reshape(weight.shape[0], -1)

    def flat_weight(self) -> Tensor:
        """The weight in its NCHW-flatten meaning (a copy when stored in map order)."""
        return self.weight if self.map_shape is None else self.to_flat_order(self.weight)

    def forward(self, x: Tensor) -> Tensor:
        if self.map_shape is None:
            return super().forward(x.flatten(1) if x.ndim == 4 else x)
        if x.ndim == 4 and tuple(x.shape[1:]) == self.map_shape and x.is_contiguous(memory_format=torch.channels_last):
            return super().forward(x.permute(0, 2, 3, 1).reshape(x.shape[0], -1))  # a view: (B, H*W*C)
        dtype = compute_dtype(x.device.type, self.weight.dtype)  # cast and permute in one copy
        bias = None if self.bias is None else self.bias.to(dtype)
        return nn.functional.linear(x.flatten(1).to(dtype), self.to_flat_order(self.weight, dtype), bias)

    def _save_to_state_dict(self, destination, prefix, keep_vars):
        super()._save_to_state_dict(destination, prefix, keep_vars)
        if self.map_shape is not None:
            weight = destination[prefix + "weight"]
            destination[prefix + "weight"] = self.to_flat_order(weight if keep_vars else weight.detach())

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys,
                              unexpected_keys, error_msgs):
        key = prefix + "weight"
        if self.map_shape is not None and key in state_dict and state_dict[key].shape == self.weight.shape:
            state_dict[key] = self.to_map_order(state_dict[key])  # load_state_dict passes its own copy of the dict
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys,
                                      unexpected_keys, error_msgs)


def make_head(trunk_dim: int, feature_dim: int, layer_norm: bool, tanh: bool,
              map_shape: tuple[int, int, int] | None = None) -> nn.Module:
    """MapLinear(trunk_dim, feature_dim) -> LayerNorm (if layer_norm) -> tanh (if tanh).

    feature_dim == 0 gives ``nn.Identity`` (z is the flattened trunk output). ``map_shape``: the
    trunk's (C, H, W) map, when it has one, so the head can read it in place. The Linear is
    orthogonally initialised with zero bias (SAC-AE, Yarats et al. 2019, code ``weight_init``).
    """
    if feature_dim == 0:
        return nn.Identity()
    layers: list[nn.Module] = [MapLinear(trunk_dim, feature_dim, map_shape)]
    if layer_norm:
        layers.append(nn.LayerNorm(feature_dim))
    if tanh:
        layers.append(nn.Tanh())
    head = nn.Sequential(*layers)
    head.apply(orthogonal_init_)
    return head


def normalise_pixels(obs: Tensor) -> Tensor:
    """uint8 or float pixel-scale (B, C, H, W) in [0, 255] -> float in [0, 1], memory format kept.

    float32, or the autocast dtype (bf16) inside an autocast region.

    The one place visrep divides by 255 (ARCHITECTURE.md, Encoder contract).
    """
    assert obs.ndim == 4, f"pixel encoders take (B, C, H, W) observations, got {tuple(obs.shape)}"
    x = obs.to(compute_dtype(obs.device.type, torch.float32))  # the conv casts to it anyway: no fp32 copy
    # one pass: scale in place when the conversion made a fresh tensor (not the caller's float input)
    return x.mul_(1.0 / 255.0) if x is not obs else x / 255.0


class Encoder(nn.Module):
    """A trunk (conv / ResNet / VGG / identity) followed by a head.

    Attributes: ``obs_shape`` (C, H, W) or (D,), ``trunk_dim`` (flattened trunk width),
    ``repr_dim`` (width of z: feature_dim, or trunk_dim when feature_dim == 0), ``trunk``, ``head``.
    ``first_conv_key``: trunk state-dict key of the first conv weight ("" if none), used to inflate
    RGB weights to stacked frames when loading.
    """

    first_conv_key = ""

    def __init__(self, obs_shape: tuple, trunk: nn.Module, feature_dim: int, layer_norm: bool,
                 tanh: bool, pixels: bool = True, trunk_dim: int | None = None):
        super().__init__()
        self.obs_shape = tuple(int(s) for s in obs_shape)
        self.pixels = pixels
        self.trunk = trunk
        self.trunk_map_shape: tuple[int, int, int] | None = None  # (C, H, W) of a 4-d trunk output
        self.trunk_dim = trunk_dim if trunk_dim is not None else self._probe_trunk_dim()
        self._head_spec = (int(feature_dim), bool(layer_norm), bool(tanh))
        self.head = self.new_head()
        self.repr_dim = feature_dim if feature_dim > 0 else self.trunk_dim

    def _probe_trunk_dim(self) -> int:
        # one dry pass on zeros gives the flattened width for any input size (no hand formulae)
        was_training = self.trunk.training
        self.trunk.eval()
        with torch.no_grad():
            dtype = torch.float32
            param = next(self.trunk.parameters(), None)
            device = param.device if param is not None else None
            h = self.trunk(torch.zeros(1, *self.obs_shape, dtype=dtype, device=device))
        self.trunk.train(was_training)
        if h.ndim == 4:
            self.trunk_map_shape = tuple(int(d) for d in h.shape[1:])
        return int(h.flatten(1).shape[1])

    def encode_trunk(self, obs: Tensor, flat: bool = True) -> Tensor:
        """obs (B, *obs_shape), uint8 or float pixel scale -> h (B, trunk_dim).

        ``flat=False`` may return the trunk's 4-d map instead, when this encoder's heads take it
        (``MapLinear``): the same features without the NCHW copy of a channels_last map. Such an h is
        only for ``self.head`` / ``self.new_head()`` heads (and detach, cat, slicing).
        """
        if self.pixels:
            forward_pixels = getattr(self.trunk, "forward_pixels", None)  # a trunk may fold the /255 in
            h = forward_pixels(obs) if forward_pixels is not None else self.trunk(normalise_pixels(obs))
        else:
            assert obs.is_floating_point(), f"state encoders take float input, got {obs.dtype}"
            h = self.trunk(obs)
        if not flat and h.ndim == 4 and self.heads_take_maps:
            return h
        return h.flatten(1)

    @property
    def heads_take_maps(self) -> bool:
        """The head starts with a MapLinear, so ``encode_trunk(obs, flat=False)`` maps can feed it."""
        return (isinstance(self.head, nn.Sequential) and isinstance(self.head[0], MapLinear)
                and self.head[0].map_shape is not None)

    def forward(self, obs: Tensor) -> Tensor:
        """obs (B, *obs_shape) -> z (B, repr_dim)."""
        return self.head(self.encode_trunk(obs, flat=False))

    def new_head(self) -> nn.Module:
        """A freshly initialised head of this encoder's architecture (e.g. the SAC-AE actor's)."""
        head = make_head(self.trunk_dim, *self._head_spec, map_shape=self.trunk_map_shape)
        param = next(self.trunk.parameters(), None)
        return head.to(param.device) if param is not None else head

    def extra_repr(self) -> str:
        return f"obs_shape={self.obs_shape}, trunk_dim={self.trunk_dim}, repr_dim={self.repr_dim}"


# ---------------------------------------------------------------- initialisers
def orthogonal_init_(module: nn.Module) -> None:
    """Linear: orthogonal weight, zero bias (SAC-AE ``weight_init``). Other modules untouched."""
    if isinstance(module, nn.Linear):
        if isinstance(module, MapLinear) and module.map_shape is not None:
            with torch.no_grad():  # drawn in the NCHW-flatten meaning, stored in map order
                module.weight.copy_(module.to_map_order(nn.init.orthogonal_(torch.empty_like(module.weight))))
        else:
            nn.init.orthogonal_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)


def delta_orthogonal_init_(module: nn.Module) -> None:
    """Conv2d: zero kernel except an orthogonal centre tap, gain relu; zero bias.

    Delta-orthogonal initialisation (Xiao et al. 2018, arXiv:1806.05393) as used by SAC-AE / DrQ
    ``weight_init``; Linear layers get ``orthogonal_init_``.
    """
    if isinstance(module, nn.Conv2d):
        assert module.kernel_size[0] == module.kernel_size[1], module.kernel_size
        with torch.no_grad():
            module.weight.zero_()
            mid = module.kernel_size[0] // 2
            nn.init.orthogonal_(module.weight[:, :, mid, mid], nn.init.calculate_gain("relu"))
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    else:
        orthogonal_init_(module)


def kaiming_init_(module: nn.Module) -> None:
    """Conv2d: He-normal fan_out (He et al. 2015), zero bias; BatchNorm: weight 1, bias 0.

    The torchvision ResNet / VGG initialisation, for trunks trained from scratch.
    """
    if isinstance(module, nn.Conv2d):
        nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.BatchNorm2d):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)


# ---------------------------------------------------------------- local weights
def read_weights(path: str | Path) -> dict[str, Tensor]:
    """A flat ``name -> tensor`` dict from a ``.safetensors`` file or a torch file (weights_only).

    A torch file may hold the dict itself or ``{"state_dict": ...}`` or ``{"model": ...}``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"weights file not found: {path} (visrep loads local files only)")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    state = torch.load(path, map_location="cpu", weights_only=True)
    for wrapper in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(wrapper), dict):
            state = state[wrapper]
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise ValueError(f"{path} holds no state dict of tensors (got {type(state).__name__})")
    return state


def inflate_first_conv(weight: Tensor, in_channels: int) -> Tensor:
    """(O, c, k, k) RGB kernel -> (O, in_channels, k, k) for stacked frames, when c divides it.

    Each frame gets the kernel divided by the number of frames, so a stack of identical frames gives
    the single-frame response (I3D-style inflation, Carreira & Zisserman 2017).
    """
    repeats = in_channels // weight.shape[1]
    assert repeats * weight.shape[1] == in_channels, (tuple(weight.shape), in_channels)
    return weight.repeat(1, repeats, 1, 1) / repeats


def load_local_weights(module: nn.Module, path: str | Path, ignore_prefixes: tuple[str, ...] = (),
                       strip_prefix: str = "", first_conv_key: str = "") -> None:
    """Load a local weights file into ``module`` strictly, with a clear report on any mismatch.

    Keys starting with ``strip_prefix`` lose it (others are dropped when it is set); keys starting
    with one of ``ignore_prefixes`` (e.g. a classifier ``"fc."``) are dropped. ``first_conv_key``
    names a conv weight that may be inflated from RGB to stacked frames. Raises ``ValueError``
    listing missing, unexpected and shape-mismatched keys.
    """
    load_state_checked(module, read_weights(path), str(path), ignore_prefixes, strip_prefix,
                       first_conv_key)


def load_state_checked(module: nn.Module, state: dict[str, Tensor], source: str,
                       ignore_prefixes: tuple[str, ...] = (), strip_prefix: str = "",
                       first_conv_key: str = "") -> None:
    """``load_local_weights`` on an in-memory state dict; ``source`` names it in errors."""
    if strip_prefix:
        state = {k[len(strip_prefix):]: v for k, v in state.items() if k.startswith(strip_prefix)}
    state = {k: v for k, v in state.items() if not k.startswith(tuple(ignore_prefixes))}
    expected = module.state_dict()
    if first_conv_key in state and first_conv_key in expected:
        want, got = expected[first_conv_key].shape, state[first_conv_key].shape
        if want != got and want[1] % got[1] == 0 and (want[0], *want[2:]) == (got[0], *got[2:]):
            state[first_conv_key] = inflate_first_conv(state[first_conv_key], want[1])
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    mismatched = [f"{k}: file {tuple(state[k].shape)} vs model {tuple(expected[k].shape)}"
                  for k in sorted(set(state) & set(expected))
                  if state[k].shape != expected[k].shape]
    if missing or unexpected or mismatched:
        raise ValueError(_mismatch_report(source, missing, unexpected, mismatched))
    module.load_state_dict(state, strict=True)


def _mismatch_report(source: str, missing: list[str], unexpected: list[str],
                     mismatched: list[str]) -> str:
    def show(keys: list[str]) -> str:
        return ", ".join(keys[:8]) + (f" ... (+{len(keys) - 8})" if len(keys) > 8 else "")

    groups = (("missing", missing), ("unexpected", unexpected), ("shape mismatch", mismatched))
    parts = [f"{name} {len(keys)}: {show(keys)}" for name, keys in groups if keys]
    return f"weights {source} do not fit the model; " + "; ".join(parts)


def load_trunk_weights(encoder: Encoder, path: str | Path) -> None:
    """Load trunk weights into ``encoder.trunk`` from a trunk-only file or a whole-encoder file.

    A whole-encoder file (keys ``trunk.*`` and ``head.*``, e.g. ``encoder.state_dict()`` saved with
    safetensors) gives its trunk; a trunk-only file (e.g. torchvision-style names) is loaded with
    classifier keys (``fc.``, ``classifier.``) dropped.
    """
    state = read_weights(path)
    whole = bool(state) and all(k.startswith(("trunk.", "head.")) for k in state)
    load_state_checked(encoder.trunk, state, str(path), ignore_prefixes=("fc.", "classifier."),
                       strip_prefix="trunk." if whole else "",
                       first_conv_key=encoder.first_conv_key)


def count_parameters(module: nn.Module) -> int:
    """Number of scalar parameters (trainable or not; buffers excluded)."""
    return sum(p.numel() for p in module.parameters())

