"""The Encoder contract (docs/methods/encoders.md): pixels -> trunk -> head -> z (B, repr_dim).

Shared pieces: the head builder, weight initialisers (orthogonal Linear, delta-orthogonal conv as in
SAC-AE), and loading trunk weights from a local safetensors / torch file (no downloads). The head's
Linear and the form trunk features take on the fast path come from the acceleration layer
(``visrep.accel.maps``).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn

from visrep.accel.maps import MapLinear, compute_dtype, trunk_output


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

    def encode_trunk(self, obs: Tensor) -> Tensor:
        """obs (B, *obs_shape), uint8 or float pixel scale -> h, the trunk features as the heads read them.

        h is (B, trunk_dim), or on the channels_last path the trunk's (B, C, H, W) map, which the heads
        (``self.head``, ``self.new_head()``) read in place (``visrep.accel.trunk_output``); either way
        ``h.flatten(1)`` is the (B, trunk_dim) vector, and h may be detached, concatenated and sliced
        along the batch.
        """
        if self.pixels:
            forward_pixels = getattr(self.trunk, "forward_pixels", None)  # a trunk may fold the /255 in
            h = forward_pixels(obs) if forward_pixels is not None else self.trunk(normalise_pixels(obs))
        else:
            assert obs.is_floating_point(), f"state encoders take float input, got {obs.dtype}"
            h = self.trunk(obs)
        return trunk_output(h, self.head)

    def forward(self, obs: Tensor) -> Tensor:
        """obs (B, *obs_shape) -> z (B, repr_dim)."""
        return self.head(self.encode_trunk(obs))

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
    if isinstance(module, MapLinear):
        module.orthogonal_()  # drawn in the NCHW-flatten meaning, stored in map order
    elif isinstance(module, nn.Linear):
        nn.init.orthogonal_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)


def delta_orthogonal_init_(module: nn.Module) -> None:
    """Conv2d / ConvTranspose2d: zero kernel except an orthogonal centre tap, gain relu; zero bias.

    Delta-orthogonal initialisation (Xiao et al. 2018, arXiv:1806.05393) as used by SAC-AE / DrQ
    ``weight_init`` (which treats the RAE decoder's deconvs like convs); Linear layers get ``orthogonal_init_``.
    """
    if isinstance(module, (nn.Conv2d, nn.ConvTranspose2d)):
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
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            return load_file(str(path))
        state = torch.load(path, map_location="cpu", weights_only=True)
    except ImportError:
        raise
    except Exception as err:  # noqa: BLE001 - any parse / unpickling failure means a bad file
        kind = "safetensors" if path.suffix == ".safetensors" else "weights_only torch"
        raise ValueError(f"weights file {path} is not a valid {kind} file ({type(err).__name__}: "
                         f"{str(err).splitlines()[0] if str(err) else ''}); point encoder.weights at a "
                         f"state dict saved with safetensors or torch.save") from None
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

