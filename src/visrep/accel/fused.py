"""Conv2d + ReLU as one oneDNN kernel for bf16 channels_last on CPU (forward), exact backward.

Eager PyTorch writes the conv's output, then reads it back and writes it again for the ReLU: on a
2-core CPU the ReLU of a (256, 32, 41, 41) bf16 map costs about as much as a third of the conv.
oneDNN's post-op applies the ReLU while the conv's output tile is still in registers. The backward
is the usual one, ``threshold_backward`` on the saved output (on its int16 bits: ``relu_backward``)
then ``convolution_backward``, so the gradients equal eager's up to bf16 rounding. Used by
``ConvTrunk`` (through ``visrep.accel.conv_relu_stack``) only where the kernel exists. Where the CPU has
AMX, the forward of the DrQ trunk's unpadded 3x3 convs runs on visrep's own kernels
(``visrep.accel.native``, ``conv_amx.c``): the stride-2 first conv over at
most 10 channels (~2x faster than oneDNN's for the stack of 9) and the stride-1 32k -> 32k-channel
layers (~10-25 % faster); the same values as oneDNN's (tested). The backward stays oneDNN's.
"""

from __future__ import annotations

import functools

import torch
from torch import Tensor, nn

from visrep.accel import native as _native


@functools.lru_cache(maxsize=1)
def fused_available() -> bool:
    """The private oneDNN op exists in this torch build and gives relu(conv) on a tiny probe; any other
    build (or a changed signature) falls back to eager conv + ReLU."""
    if not (torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise")):
        return False
    try:
        probe = torch.Generator().manual_seed(0)  # its own generator: the probe must not move the run's RNG
        x = torch.randn(1, 2, 5, 5, generator=probe).to(torch.bfloat16).contiguous(memory_format=torch.channels_last)
        w = torch.randn(3, 2, 3, 3, generator=probe).to(torch.bfloat16).contiguous(memory_format=torch.channels_last)
        out = torch.ops.mkldnn._convolution_pointwise(x, w, None, [0, 0], [1, 1], [1, 1], 1, "relu", [], "")
        return bool(torch.allclose(out.float(), torch.relu(torch.nn.functional.conv2d(x, w)).float(), atol=1e-2))
    except (RuntimeError, TypeError):
        return False


def wants_fused(x: Tensor) -> bool:
    """bf16 autocast on CPU with a 4-d channels_last input: the setting the fused kernel is for."""
    return (x.device.type == "cpu" and torch.is_autocast_enabled("cpu")
            and torch.get_autocast_dtype("cpu") == torch.bfloat16
            and x.ndim == 4 and x.is_contiguous(memory_format=torch.channels_last) and fused_available())


def relu_backward(grad: Tensor, out: Tensor, inplace: bool = False) -> Tensor:
    """``grad * (out > 0)`` for a ReLU output ``out``. For bf16 it runs on the int16 bit patterns:
    a ReLU output is +0 or positive, and a non-negative bf16 is positive as an int16 exactly when it
    is > 0, so the result is bit-identical; the integer kernel is 2-4x faster than the bf16 one on a
    channels_last map here (the float kernel converts every element to fp32 and back).

    ``inplace`` writes the result into ``grad`` (~20 % faster on these maps: no fresh 27 MB buffer);
    only for a gradient nobody else holds."""
    if grad.dtype == out.dtype == torch.bfloat16 and grad.stride() == out.stride():
        g16, o16 = grad.view(torch.int16), out.view(torch.int16)
        if inplace:
            torch.ops.aten.threshold_backward.grad_input(g16, o16, 0, grad_input=g16)
            return grad
        return torch.ops.aten.threshold_backward(g16, o16, 0).view(torch.bfloat16)
    return torch.ops.aten.threshold_backward(grad, out, 0)


class _ConvReLU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor | None, stride: list, padding: list,
                private_grad: bool = False) -> Tensor:
        out = None  # visrep's AMX kernels where they apply (they check the shapes), else oneDNN's
        if list(padding) == [0, 0] and stride[0] == stride[1]:
            out = _native.conv3x3_relu(x, weight, bias, stride[0])
        if out is None:
            out = torch.ops.mkldnn._convolution_pointwise(x, weight, bias, padding, stride, [1, 1], 1, "relu", [], "")
        ctx.save_for_backward(x, weight, out)
        ctx.conv = (stride, padding, bias is not None, private_grad)
        return out

    @staticmethod
    def backward(ctx, grad: Tensor):
        x, weight, out = ctx.saved_tensors
        stride, padding, has_bias, private_grad = ctx.conv
        # a flat (NCHW-order) h sends the last layer an NCHW gradient; a mixed-format threshold runs ~15x
        # slower than one copy to channels_last followed by a same-format one. A MapLinear head reading the
        # map in place sends it channels_last already, and the copy is a no-op.
        cl = grad.contiguous(memory_format=torch.channels_last)
        # the mask may overwrite the gradient when it is ours alone: a copy made here, or (private_grad)
        # the input gradient of the next fused layer, which nothing else reads
        grad = relu_backward(cl, out, inplace=private_grad or cl is not grad)
        mask = [ctx.needs_input_grad[0], ctx.needs_input_grad[1], has_bias and ctx.needs_input_grad[2]]
        grad_x, grad_w, grad_b = torch.ops.aten.convolution_backward(
            grad, x, weight, [weight.shape[0]] if has_bias else None, stride, padding, [1, 1], False, [0, 0], 1, mask)
        return grad_x, grad_w, grad_b, None, None, None


def conv_relu(conv: nn.Conv2d, x: Tensor, scale: float = 1.0, private_grad: bool = False) -> Tensor:
    """relu(conv(scale * x)) in bf16 through the fused kernel, computed as relu(conv(x; scale * W)).

    The casts (and the scaling) stay outside the Function, so autograd maps the bf16 weight gradients
    back to the fp32 parameters, as autocast does for ``nn.Conv2d``. ``private_grad``: the output is
    read by one other fused layer only, so its gradient (that layer's input gradient) may be masked in
    place; leave it False for an output anything else may read.
    """
    dtype = torch.bfloat16
    with torch.autocast("cpu", enabled=False):
        weight = conv.weight * scale if scale != 1.0 else conv.weight
        bias = None if conv.bias is None else conv.bias.to(dtype)
        return _ConvReLU.apply(x.to(dtype), weight.to(dtype), bias, list(conv.stride), list(conv.padding),
                               private_grad)


def conv_relu_stack(convs: nn.Sequential, x: Tensor, first_scale: float = 1.0) -> Tensor | None:
    """A (Conv2d, ReLU)* stack on the fused kernel, ``first_scale`` folded into the first conv's weight;
    None where the kernel does not apply (not bf16 autocast on CPU with a channels_last input, or a
    torch build without it): the caller then runs the stack eagerly.

    Each inner layer's output feeds only the next, so its gradient may be masked in place."""
    if not wants_fused(x):
        return None
    last = len(convs) - 2
    for i in range(0, len(convs), 2):
        x = conv_relu(convs[i], x, scale=first_scale if i == 0 else 1.0, private_grad=i < last)
    return x
