"""AIC's dynamics heads (docs/methods/aic_objectives.md; AIC study Eq. 12-14) and ``sac_aux``.

A reward head R and a next-state head P read (s_t, a_t); a decoder G reconstructs the next
observation from P's prediction (Eq. 13: G(P(s_t, a_t)), not G(s_{t+1})). Detach choices: the
next-state target s_{t+1} is a constant (stop-gradient, as the DBC code's transition loss and BYOL-style
predictors do: a target that moves with the loss lets the encoder collapse it); the decoder's gradient
runs through P into s_t, so the encoder learns states whose predicted successor is decodable. The AIC
agent calls ``DynamicsHeads.loss`` in its online-encoder step; ``SACAux`` wraps the same heads as a
standard objective ("SAC + auxiliary (Eq. 12-13)") for any SAC preset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from visrep import augment
from visrep.encoders.base import delta_orthogonal_init_
from visrep.objectives.aic_functional import dynamics_terms, pixel_target
from visrep.objectives.base import Objective
from visrep.objectives.joint_functional import latest_frame
from visrep.types import Batch


def head_mlp(in_dim: int, hidden_dim: int, out_dim: int) -> nn.Sequential:
    """Linear -> LayerNorm -> ReLU -> Linear: the DBC code's transition model and reward decoder."""
    return nn.Sequential(
        nn.Linear(in_dim, hidden_dim), nn.LayerNorm(hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, out_dim)
    )


@torch.no_grad()
def encode_next(encoder: nn.Module, next_obs: Tensor) -> Tensor:
    """s_{t+1} = encoder(next_obs) as a constant target: no grad, eval mode (BatchNorm on its running
    statistics, left unchanged, as SAC's target passes do), the encoder's mode restored after."""
    training = encoder.training
    encoder.eval()
    try:
        return encoder(next_obs).float()
    finally:
        encoder.train(training)


class UpsampleDecoder(nn.Module):
    """s (B, D) -> FC -> ReLU -> (B, channels, ceil(H/8), ceil(W/8)) -> 3 x [4x4 stride-2 deconv,
    ReLU] -> 3x3 conv -> crop to (B, C, H, W). Eight times upsampling keeps the FC small for 1024-d
    states and 84x420 inputs (an SAC-AE decoder's FC to 35x35 maps would hold 40M weights there)."""

    def __init__(self, repr_dim: int, out_shape: tuple[int, int, int], channels: int = 32):
        super().__init__()
        out_channels, self.height, self.width = out_shape
        self.start = (channels, math.ceil(self.height / 8), math.ceil(self.width / 8))
        self.fc = nn.Linear(repr_dim, math.prod(self.start))
        self.deconvs = nn.ModuleList(
            nn.ConvTranspose2d(channels, channels, 4, stride=2, padding=1) for _ in range(3)
        )
        self.out = nn.Conv2d(channels, out_channels, 3, padding=1)
        self.apply(delta_orthogonal_init_)

    def forward(self, z: Tensor) -> Tensor:
        x = torch.relu(self.fc(z)).view(-1, *self.start)
        for deconv in self.deconvs:
            x = torch.relu(deconv(x))
        return self.out(x)[:, :, : self.height, : self.width]  # no activation: targets in [-0.5, 0.5]


class DynamicsHeads(nn.Module):
    """R(s, a), P(s, a) and G(P(s, a)) with ``loss`` = L_reward + L_state + L_dec (Eq. 12-13)."""

    def __init__(
        self,
        repr_dim: int,
        action_dim: int,
        obs_shape: tuple,
        hidden_dim: int,
        *,
        target: Literal["stack", "latest"] = "stack",
        frame_channels: int = 3,
        decoder_channels: int = 32,
    ):
        super().__init__()
        if len(obs_shape) != 3:
            raise ValueError(f"dynamics heads decode pixels (C, H, W), got obs_shape {tuple(obs_shape)}")
        if target not in ("stack", "latest"):
            raise ValueError(f"dynamics target={target!r}; choose stack or latest")
        stack_channels, height, width = obs_shape
        if target == "latest" and stack_channels % frame_channels:
            raise ValueError(f"frame_channels={frame_channels} does not divide the {stack_channels} channels")
        self.target, self.frame_channels = target, frame_channels
        out_channels = stack_channels if target == "stack" else frame_channels
        self.reward = head_mlp(repr_dim + action_dim, hidden_dim, 1)
        self.transition = head_mlp(repr_dim + action_dim, hidden_dim, repr_dim)
        self.decoder = UpsampleDecoder(repr_dim, (out_channels, height, width), decoder_channels)

    def terms(self, z: Tensor, action: Tensor, reward: Tensor, next_z: Tensor, next_obs: Tensor) -> dict[str, Tensor]:
        """z: (B, D) s_t with grad; action: (B, A); reward: (B, 1) r_t; next_z: (B, D) s_{t+1} (detached
        here); next_obs: (B, C, H, W) pixels o_{t+1} — one-step quantities (``Batch.transition``).
        Returns the three fp32 scalars {"reward": L_reward, "state": L_state, "dec": L_dec}."""
        state_action = torch.cat([z, action.to(z.dtype)], dim=1)
        next_pred = self.transition(state_action).float()
        target = next_obs if self.target == "stack" else latest_frame(next_obs, self.frame_channels)
        l_reward, l_state, l_dec = dynamics_terms(
            self.reward(state_action).float(), reward.float(), next_pred, next_z.detach().float(),
            self.decoder(next_pred.to(z.dtype)).float(), pixel_target(target),
        )
        return {"reward": l_reward, "state": l_state, "dec": l_dec}

    def loss(
        self, z: Tensor, action: Tensor, reward: Tensor, next_z: Tensor, next_obs: Tensor, transition: bool = True
    ) -> tuple[Tensor, dict[str, float]]:
        """``terms`` summed unweighted (Eq. 12-13). ``transition=False`` leaves out L_state, the
        latent transition term of Eq. 12 (P still feeds the decoder). The "AIC w/o L_trans" ablation
        drops the *topology* term, which is ``TopologyDistillation``'s, not this one.
        Returns L_reward + [L_state] + L_dec and ``dynamics/*`` metrics."""
        t = self.terms(z, action, reward, next_z, next_obs)
        l_reward, l_state, l_dec = t["reward"], t["state"], t["dec"]
        loss = l_reward + l_dec + (l_state if transition else 0.0)
        return loss, {
            "dynamics/loss": loss.item(),
            "dynamics/reward": l_reward.item(),
            "dynamics/state": l_state.item(),
            "dynamics/dec": l_dec.item(),
        }


@dataclass(frozen=True)
class SACAuxConfig:
    """SAC + auxiliary (AIC Sec. 4.2, Fig. 6 / 8): the dynamics heads as SAC's auxiliary loss."""

    name: str = "sac_aux"
    hidden_dim: int = 512  # the DBC code's transition / reward width (AIC states none)
    decoder_channels: int = 32
    target: str = "stack"  # Eq. 13 decodes o_{t+1}, the stacked observation; latest: its newest frame
    frame_channels: int = 3
    transition: bool = True  # include L_state
    next_augment: str = "none"  # a view of next_obs for s_{t+1}; shift when the agent shifts obs
    augment_pad: int = 4
    lr: float = 1e-3  # Adam over the heads (AIC: "Adam for all modules")

    def __post_init__(self) -> None:
        if self.hidden_dim < 1 or self.decoder_channels < 1 or self.frame_channels < 1:
            raise ValueError("objective.hidden_dim, decoder_channels and frame_channels must be >= 1")
        if self.target not in ("stack", "latest"):
            raise ValueError(f"objective.target={self.target!r}; choose stack or latest")
        if self.next_augment not in augment.SHAPE_KEEPING:
            raise ValueError(
                f"objective.next_augment={self.next_augment!r}; choose one of: {', '.join(augment.SHAPE_KEEPING)}"
            )


class SACAux(Objective):
    """Eq. 12-13 on the critic's z: s_{t+1} from the encoder on next_obs without grad (``encode_next``)."""

    def __init__(self, cfg: SACAuxConfig, repr_dim: int, obs_shape: tuple, action_dim: int):
        super().__init__()
        self.cfg, self.lr = cfg, cfg.lr
        self.heads = DynamicsHeads(
            repr_dim, action_dim, obs_shape, cfg.hidden_dim, target=cfg.target,
            frame_channels=cfg.frame_channels, decoder_channels=cfg.decoder_channels,
        )
        self.next_view = augment.build(cfg.next_augment, pad=cfg.augment_pad)

    def loss(self, encoder: nn.Module, batch: Batch, z: Tensor | None = None) -> tuple[Tensor, dict[str, float]]:
        if z is None:
            z = encoder(batch.obs)
        next_z = encode_next(encoder, self.next_view(batch.next_obs))
        return self.heads.loss(z, batch.action, batch.reward, next_z, batch.next_obs, self.cfg.transition)


def make_sac_aux(cfg: SACAuxConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> SACAux:
    """The ``sac_aux`` objective for pixel observations and Box actions of ``action_shape`` (A,)."""
    if len(obs_shape) != 3 or len(action_shape) != 1:
        raise ValueError(
            f"objective sac_aux needs pixels (C, H, W) and Box actions (A,), "
            f"got {tuple(obs_shape)} and {tuple(action_shape)}"
        )
    return SACAux(cfg, encoder.repr_dim, tuple(obs_shape), int(action_shape[0]))
