"""Small shared helpers: seeding and RNG state, devices, autocast."""

from __future__ import annotations

import contextlib
import random

import numpy as np
import torch


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_state() -> dict:
    """Every global RNG's state as weights_only-loadable tensors / lists."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "gauss": float(np_state[4])},
        "python": {"version": py_state[0], "state": list(py_state[1]), "gauss": py_state[2]},
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={name} but torch sees no CUDA GPU; use device=cpu or install a CUDA torch")
    return device


# bf16 must beat fp32 by this factor on a probe matmul for precision=auto to choose it
BF16_AUTO_SPEEDUP = 1.2


def resolve_precision(precision: str, device: torch.device | str) -> str:
    """``precision`` fp32 | bf16 as given; ``auto``: bf16 where a probe matmul runs at least
    ``BF16_AUTO_SPEEDUP`` times faster in bf16 than in fp32 on ``device`` (AMX or AVX512-BF16 CPUs, recent
    GPUs), else fp32 (an AVX2-only CPU emulates bf16 at a fraction of fp32's speed). Probed once per process
    (``accel.bf16_speedup``), never read from a list of CPU features; ``visrep doctor`` prints the choice."""
    if precision != "auto":
        return precision
    from visrep.accel.mlp_update import bf16_speedup

    return "bf16" if bf16_speedup(torch.device(device).type, 256) >= BF16_AUTO_SPEEDUP else "fp32"


def autocast(device: torch.device, precision: str):
    """bf16 autocast context for network passes on CPU or GPU; a no-op for fp32."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def generator_state(rng: np.random.Generator) -> dict:
    """A numpy Generator's state as plain ints (weights_only-loadable)."""
    s = rng.bit_generator.state
    return {"bit_generator": s["bit_generator"], "state": {k: int(v) for k, v in s["state"].items()},
            "has_uint32": int(s["has_uint32"]), "uinteger": int(s["uinteger"])}


def set_generator_state(rng: np.random.Generator, state: dict) -> None:
    rng.bit_generator.state = state
