"""AIC's momentum adaptor encoder f^m (docs/methods/aic.md; AIC Sec. 3.2, Eq. 1-2).

f^m is a momentum copy theta^m of the online encoder f^o in which every 3x3 conv gets a parallel 1x1
conv adaptor beta_l: x_{l+1} = theta^m_l * x_l + beta_l * x_l (Eq. 1). The copy keeps f^o's exact
architecture (same modules, same state-dict keys), so Eq. 2 is one ``visrep.ops.soft_update_`` of the
copy towards f^o and a loaded encoder part syncs into it (``target_networks``). The adaptors live beside
it (``adaptors``) and join the copy's convs through forward hooks; they start at zero, so f^m equals its
momentum copy at the start (the paper states no initialisation; zero is the adapter convention that
leaves the copied network's function intact). Only the adaptors take gradients: theta^m moves by EMA
alone. The fused conv + ReLU kernel reads a conv's weight directly and would skip the adaptor, so the
copy's trunk runs its eager path (``fuse_relu`` off).
"""

from __future__ import annotations

import copy
from typing import Literal

import torch
from torch import Tensor, nn

from visrep.ops import soft_update_

Convention = Literal["printed", "usual"]


def momentum_source_weight(tau: float, convention: Convention) -> float:
    """The weight of the *online* weights theta^o in one Eq. 2 step, i.e. ``soft_update_``'s tau.

    printed: theta^m <- tau theta^m + (1 - tau) theta^o, as Eq. 2 is printed (tau = 0.05 keeps 5 % of
    the old momentum weights per step) -> source weight 1 - tau. usual: theta^m <- (1 - tau) theta^m +
    tau theta^o, the MoCo / BYOL / CURL reading of a "momentum factor" of 0.05 -> source weight tau.
    """
    if not 0.0 <= tau <= 1.0:
        raise ValueError(f"momentum tau={tau} must lie in [0, 1]")
    if convention == "printed":
        return 1.0 - tau
    if convention == "usual":
        return tau
    raise ValueError(f"momentum_convention={convention!r}; choose printed or usual")


class _AddAdaptor:
    """Forward hook on a 3x3 conv: output + adaptor(input), the adaptor reading the input on the conv's
    output grid (a 1x1 conv at the conv's stride over the input cropped by k // 2 - padding per side).

    A callable object rather than a closure, so ``copy.deepcopy`` of the encoder copies the adaptor
    it refers to together with the ``adaptors`` list (one memo)."""

    def __init__(self, adaptor: nn.Conv2d, crop: int):
        self.adaptor, self.crop = adaptor, crop

    def __call__(self, module: nn.Module, inputs: tuple[Tensor, ...], output: Tensor) -> Tensor:
        x = inputs[0]
        if self.crop:
            x = x[..., self.crop:-self.crop, self.crop:-self.crop]
        return output + self.adaptor(x)


def adaptable_convs(module: nn.Module) -> list[tuple[str, nn.Conv2d]]:
    """The 3x3 convs of ``module`` (named, in module order) that Eq. 1 pairs with an adaptor; 1x1
    downsample shortcuts and a ResNet's 7x7 stem are not 3x3 and get none."""
    return [(name, m) for name, m in module.named_modules()
            if isinstance(m, nn.Conv2d) and tuple(m.kernel_size) == (3, 3)]


class MomentumAdaptorEncoder(nn.Module):
    """f^m(obs; theta^m, beta) -> s^m (B, repr_dim): the momentum copy with 1x1 adaptors (Eq. 1).

    Attributes: ``momentum`` (theta^m, f^o's architecture, no gradients), ``adaptors`` (beta, one
    zero-initialised bias-free 1x1 conv per 3x3 conv, in module order), ``adaptor_names`` (the conv
    each adaptor sits beside), ``repr_dim``. ``forward`` and ``encode_trunk`` follow the Encoder contract.
    The copy runs in eval mode (BatchNorm on the running statistics copied from f^o by each EMA step).
    """

    def __init__(self, online: nn.Module):
        super().__init__()
        self.momentum = copy.deepcopy(online).requires_grad_(False).eval()
        for module in self.momentum.modules():
            if hasattr(module, "fuse_relu"):
                module.fuse_relu = False  # the fused kernel would bypass the adaptor hooks
        convs = adaptable_convs(self.momentum)
        if not convs:
            raise ValueError(f"{type(online).__name__} has no 3x3 conv to attach an adaptor to (AIC Eq. 1)")
        self.adaptor_names = [name for name, _ in convs]
        self.adaptors = nn.ModuleList()
        for _, conv in convs:
            assert conv.dilation == (1, 1) and conv.groups == 1, (conv.dilation, conv.groups)
            crop = 1 - int(conv.padding[0])
            assert crop >= 0 and conv.padding[0] == conv.padding[1], conv.padding
            adaptor = nn.Conv2d(conv.in_channels, conv.out_channels, 1, stride=conv.stride, bias=False)
            nn.init.zeros_(adaptor.weight)  # f^m starts as the momentum copy itself
            adaptor.to(device=conv.weight.device)
            self.adaptors.append(adaptor)
            conv.register_forward_hook(_AddAdaptor(adaptor, crop))
        self.repr_dim = int(online.repr_dim)

    def train(self, mode: bool = True) -> MomentumAdaptorEncoder:
        super().train(mode)
        self.momentum.eval()  # always: its statistics are f^o's, copied by the EMA
        return self

    def encode_trunk(self, obs: Tensor) -> Tensor:
        return self.momentum.encode_trunk(obs)

    def forward(self, obs: Tensor) -> Tensor:
        """obs (B, *obs_shape) uint8 or pixel-scale float -> s^m (B, repr_dim)."""
        return self.momentum(obs)

    @torch.no_grad()
    def update_momentum(self, online: nn.Module, tau: float, convention: Convention) -> float:
        """One Eq. 2 step of theta^m towards ``online``'s weights (buffers copied); returns the weight
        the online weights got (``momentum_source_weight``)."""
        weight = momentum_source_weight(tau, convention)
        soft_update_(self.momentum, online, weight)
        return weight
