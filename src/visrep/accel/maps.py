"""The map-order head: a Linear that reads a channels_last trunk map in place (docs/methods/encoders.md).

A conv trunk run in channels_last returns an NHWC map; flattening it in the NCHW order a Linear's
weight expects is a copy of the whole map (20 MB at 256 x 32 x 35 x 35 in bf16) and its gradient
comes back NCHW, which the fused conv's backward must copy again. ``MapLinear`` stores its weight in
the map's (H, W, C) order instead, so the map is read through a free view. ``trunk_output`` is the
one decision of which form an encoder hands its heads.
"""

from __future__ import annotations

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

    @torch.no_grad()
    def orthogonal_(self) -> None:
        """Orthogonal weight drawn in the NCHW-flatten meaning (the same draw as a flat Linear's),
        zero bias (SAC-AE ``weight_init``)."""
        flat = nn.init.orthogonal_(torch.empty_like(self.weight))
        self.weight.copy_(flat if self.map_shape is None else self.to_map_order(flat))
        if self.bias is not None:
            nn.init.zeros_(self.bias)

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


def takes_maps(head: nn.Module) -> bool:
    """``head`` starts with a MapLinear that knows its map's shape, so it reads 4-d trunk maps."""
    first = head[0] if isinstance(head, nn.Sequential) and len(head) else head
    return isinstance(first, MapLinear) and first.map_shape is not None


def trunk_output(h: Tensor, head: nn.Module) -> Tensor:
    """The trunk's output as ``head`` (and every head of the same architecture) reads it.

    A channels_last 4-d map whose flattening would be a copy stays a map when the head reads maps in
    place (no NCHW copy of it, and its gradient comes back channels_last); anything else is
    flattened to (B, trunk_dim), a free view for an NCHW map (or a 1 x 1 one, which is both). Either
    way ``h.flatten(1)`` is the (B, trunk_dim) feature vector.
    """
    if (h.ndim == 4 and takes_maps(head) and h.is_contiguous(memory_format=torch.channels_last)
            and not h.is_contiguous()):
        return h
    return h.flatten(1)
