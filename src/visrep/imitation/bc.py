"""Behaviour cloning: BC-MLP on a frozen encoder, and augmented end-to-end BC (ABC)
(docs/methods/imitation.md; the study's Sec. 4.1 and 4.2.2, MLP after VINN).

One policy, two gradient flows, chosen by the encoder it is given:
- **BC on frozen features** (``encoder.freeze=true``): the encoder runs under ``no_grad``; only the
  MLP (hidden 1000, 2048, ReLU) learns, by MSE to the expert action, Adam 1e-3.
- **ABC** (trainable encoder): encoder and MLP are trained together on augmented observations,
  ``translate`` (at most 20 % of width / height, zero fill) or ``crop`` (crop+resize: a window of at
  least ``H - crop_pixels`` pixels, at most 8 of 84 cropped, i.e. >= 76 x 76, resized back).
Acting is deterministic: the MLP's output clipped to the action bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from visrep import accel, augment
from visrep.agents.networks import evaluating
from visrep.encoders.pretrained import encoder_frozen
from visrep.errors import ConfigError, check_finite
from visrep.types import Batch
from visrep.utils import autocast

MAX_TRANSLATE = 0.2  # the study: translation at most 20 % of the image width / height
MIN_CROP_FRACTION = 76 / 84  # the study: crops no smaller than 76 x 76 of 84 x 84


@dataclass(frozen=True)
class BCConfig:
    name: str = "bc"
    hidden: tuple[int, ...] = (1000, 2048)  # the MLP's hidden widths (VINN / the study)
    lr: float = 1e-3  # Adam, for the MLP and (ABC) the encoder
    batch_size: int = 256
    augment: Literal["none", "translate", "crop"] = "none"  # ABC's augmentation of each batch
    translate_frac: float = MAX_TRANSLATE  # largest move, as a fraction of height / width
    crop_pixels: int = 8  # most pixels cropped per dimension (84 -> >= 76), then resized back
    grad_clip: float = 0.0  # max global gradient norm; 0: off

    def __post_init__(self) -> None:
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"agent.hidden={list(self.hidden)} must be positive widths, e.g. [1000,2048]")
        if not 0 < self.translate_frac <= MAX_TRANSLATE:
            raise ValueError(f"agent.translate_frac={self.translate_frac} must be in (0, {MAX_TRANSLATE}] "
                             "(the study translates at most 20 %)")
        if self.crop_pixels < 0 or self.lr <= 0 or self.batch_size < 1 or self.grad_clip < 0:
            raise ValueError("agent.crop_pixels and agent.grad_clip must be >= 0, agent.lr and agent.batch_size > 0")


def bc_mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int) -> nn.Sequential:
    """Linear -> ReLU per hidden width, then a linear output (PyTorch's default init, as VINN)."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.ReLU()]
        in_dim = width
    return nn.Sequential(*layers, nn.Linear(in_dim, out_dim))


def build_augmentation(cfg: BCConfig, obs_shape: tuple):
    """ABC's augmentation for (C, H, W) observations, ``fn(x) -> x`` of the same shape, or None.

    Raises ConfigError when a crop would be smaller than the study's 76 / 84 of the image."""
    if cfg.augment == "none":
        return None
    if cfg.augment == "translate":
        return augment.build("translate", max_frac=cfg.translate_frac)
    height, width = int(obs_shape[-2]), int(obs_shape[-1])
    min_size = min(height, width) - cfg.crop_pixels
    if min_size < math.ceil(MIN_CROP_FRACTION * min(height, width)):
        raise ConfigError(f"agent.crop_pixels={cfg.crop_pixels} crops {height}x{width} images below "
                          f"{MIN_CROP_FRACTION * min(height, width):.1f} pixels (the study keeps >= 76 of 84); "
                          f"use at most {min(height, width) - math.ceil(MIN_CROP_FRACTION * min(height, width))}")
    return augment.get("resized_crop", min_size=min_size)


class BCPolicy:
    """Encoder -> MLP -> action, trained by MSE to the expert's action; the agent contract."""

    trains = True

    def __init__(self, cfg: BCConfig, encoder: nn.Module, obs_shape: tuple, action_space, device: torch.device,
                 precision: str = "fp32", channels_last: bool = False):
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.encoder = encoder.to(device)
        self.inputs = accel.InputPath(precision, channels_last, tuple(obs_shape))  # memory format, bf16 cast
        self.inputs.place(self.encoder)
        self.frozen = encoder_frozen(encoder)
        action_dim = int(np.prod(action_space.shape))
        self.actor = bc_mlp(int(encoder.repr_dim), tuple(cfg.hidden), action_dim).to(device)
        self.low = torch.as_tensor(action_space.low, dtype=torch.float32, device=device)
        self.high = torch.as_tensor(action_space.high, dtype=torch.float32, device=device)
        self.augment = build_augmentation(cfg, obs_shape)
        params = list(self.actor.parameters()) + ([] if self.frozen else list(self.encoder.parameters()))
        self.opt = torch.optim.Adam(params, lr=cfg.lr)

    @property
    def on_features(self) -> bool:
        """True when updates may run on precomputed features: frozen encoder, no augmentation."""
        return self.frozen and self.augment is None

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        obs_t = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        with evaluating(self.encoder, self.actor), autocast(self.device, self.precision):
            action = self.actor(self.encoder(self.inputs(obs_t))).float()
        return torch.maximum(torch.minimum(action, self.high), self.low)[0].cpu().numpy()

    def encode(self, obs: Tensor) -> Tensor:
        """z for an update: augmented (ABC) and with grad when the encoder trains, else under no_grad."""
        if self.augment is not None:
            obs = self.augment(obs)
        obs = self.inputs(obs)
        with torch.no_grad() if self.frozen else torch.enable_grad(), autocast(self.device, self.precision):
            return self.encoder(obs).float()  # frozen: BC's loss must never reach the encoder

    def update(self, batch: Batch, step: int) -> dict[str, float]:
        """Augment (ABC), encode, MSE to the expert action, one Adam step."""
        batch = batch.to(self.device)
        return self.update_features(self.encode(batch.obs), batch.action, step)

    def update_features(self, z: Tensor, action: Tensor, step: int) -> dict[str, float]:
        """One step on given features z (B, repr_dim): the frozen path on cached embeddings."""
        with autocast(self.device, self.precision):
            prediction = self.actor(z.to(self.device)).float()
        loss = F.mse_loss(prediction, action.to(self.device).float())
        check_finite(loss.item(), "bc/loss", f"step {step}")
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            params = [p for group in self.opt.param_groups for p in group["params"]]
            torch.nn.utils.clip_grad_norm_(params, self.cfg.grad_clip)
        self.opt.step()
        return {"bc/loss": float(loss.item())}

    def parts(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "actor": self.actor}

    def state_dict(self) -> dict:
        return {"encoder": self.encoder.state_dict(), "actor": self.actor.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.encoder.load_state_dict(state["encoder"])
        self.actor.load_state_dict(state["actor"])
        self.opt.load_state_dict(state["opt"])


def make_bc(cfg: BCConfig, encoder: nn.Module, obs_shape: tuple, action_space, device: torch.device,
            objective=None, precision: str = "fp32", channels_last: bool = False) -> BCPolicy:
    """The agent factory (``agent.name=bc``): BC on a frozen encoder, or ABC on a trainable one."""
    if objective is not None:
        raise ConfigError("agent bc trains by the BC loss alone: use objective.name=none")
    return BCPolicy(cfg, encoder, obs_shape, action_space, device, precision, channels_last)
