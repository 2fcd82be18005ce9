"""DrQ-v2 (Yarats et al. 2021): deterministic actor with scheduled clipped exploration noise, n-step DDPG.

Docs: docs/methods/drqv2.md. The encoder's head plays DrQ-v2's critic trunk (Linear, LayerNorm, tanh);
the actor owns a fresh head on detached conv features. The conv encoder is not EMA'd (as in DrQ-v2);
only the critic and its head have targets. n-step returns come from the replay buffer.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from visrep import accel
from visrep.agents.augmentation import AGENT_AUGMENTS, agent_augment
from visrep.agents.networks import TwinQ, adam, evaluating, mlp
from visrep.agents.targets import soft_update_, td_target
from visrep.encoders.pretrained import encoder_frozen, set_trainable_
from visrep.errors import check_sizes
from visrep.step import guarded_step
from visrep.types import Batch
from visrep.utils import autocast


@dataclass(frozen=True)
class DrQv2Config:
    """Defaults: DrQ-v2's easy/medium task settings (lr 1e-4, batch 256, tau 0.01, clip 0.3)."""
    # where update() reports its batch-mean Q and critic loss: the divergence guard reads them (train/divergence.py)
    value_keys: ClassVar[tuple[str, str]] = ("critic/q", "critic/loss")

    name: str = "drqv2"
    batch_size: int = 256
    hidden_dim: int = 1024
    hidden_depth: int = 2
    lr: float = 1e-4
    critic_tau: float = 0.01
    std_init: float = 1.0
    std_final: float = 0.1
    std_duration: int = 500_000  # agent steps of the linear exploration-noise schedule
    std_clip: float = 0.3
    augment: str = "shift"
    augment_pad: int = 4
    oscillation_window: int = 0  # > 0: the AIC study's oscillation indicator of the encoder's last conv over T updates

    def __post_init__(self):
        check_sizes(self, "agent", ("batch_size", "hidden_dim", "hidden_depth"))
        check_sizes(self, "agent", ("oscillation_window",), minimum=0)
        if self.augment not in AGENT_AUGMENTS:
            raise ValueError(f"agent.augment={self.augment!r}; choose one of: {', '.join(AGENT_AUGMENTS)}")


def scheduled_std(cfg: DrQv2Config, step: int) -> float:
    """Linear decay from std_init to std_final over std_duration agent steps, then constant."""
    mix = float(np.clip(step / max(cfg.std_duration, 1), 0.0, 1.0))
    return (1.0 - mix) * cfg.std_init + mix * cfg.std_final


def clipped_noise_action(mu: Tensor, std: float, clip: float | None) -> Tensor:
    """mu + clip(N(0, std^2), -clip, clip), kept inside the action box [-1, 1]."""
    noise = torch.randn_like(mu) * std
    if clip is not None:
        noise = noise.clamp(-clip, clip)
    return (mu + noise).clamp(-1.0, 1.0)


class DeterministicActor(nn.Module):
    def __init__(self, head: nn.Module, repr_dim: int, action_dim: int, hidden_dim: int, hidden_depth: int):
        super().__init__()
        self.head = head
        self.net = mlp(repr_dim, hidden_dim, action_dim, hidden_depth)

    def forward(self, h: Tensor) -> Tensor:
        return torch.tanh(self.net(self.head(h)).float())


class DrQv2:
    def __init__(self, cfg: DrQv2Config, encoder: nn.Module, obs_shape: tuple, action_space,
                 device: torch.device, objective: nn.Module | None = None, precision: str = "fp32",
                 channels_last: bool = False):
        if objective is not None:
            raise ValueError("drqv2 takes no auxiliary objective here; use agent.name=sac with objective.name=...")
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.inputs = accel.InputPath(precision, channels_last, obs_shape)
        action_dim = int(np.prod(action_space.shape))
        self.encoder = encoder.to(self.device)
        self.inputs.place(self.encoder)
        self.frozen = encoder_frozen(encoder)
        self.head_target = copy.deepcopy(self.encoder.head).requires_grad_(False)
        self.critic = TwinQ(encoder.repr_dim, action_dim, cfg.hidden_dim, cfg.hidden_depth).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor = DeterministicActor(encoder.new_head(), encoder.repr_dim, action_dim, cfg.hidden_dim,
                                        cfg.hidden_depth).to(self.device)
        # every encoder parameter, frozen or not: Adam skips those without a gradient and keeps their
        # state, so set_encoder_trainable(True) resumes stepping them where they stopped
        self.critic_opt = adam(list(self.critic.parameters()) + list(self.encoder.parameters()), lr=cfg.lr)
        self.actor_opt = adam(self.actor.parameters(), lr=cfg.lr)
        self.aug = agent_augment(cfg.augment, cfg.augment_pad, self.inputs)

    def set_encoder_trainable(self, trainable: bool) -> None:
        """Freeze or unfreeze the encoder (trunk and head) between stages; ``requires_grad``, train /
        eval mode and ``self.frozen`` follow, and the critic optimizer skips it while frozen (keeping
        its Adam state). ``head_target`` keeps its EMA of the (then fixed) head."""
        set_trainable_(self.encoder, trainable)
        self.frozen = encoder_frozen(self.encoder)

    def _trunk(self, obs: Tensor) -> Tensor:
        """Trunk features h, in the form the encoder's heads read."""
        with autocast(self.device, self.precision):
            return self.encoder.encode_trunk(self.inputs(obs))

    def _q(self, critic: nn.Module, head: nn.Module, h: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        with autocast(self.device, self.precision):
            q1, q2 = critic(head(h), action)
        return q1.float(), q2.float()

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        obs_t = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        with evaluating(self.encoder, self.actor), autocast(self.device, self.precision):
            mu = self.actor(self._trunk(obs_t))
        action = mu if eval_mode else clipped_noise_action(mu, scheduled_std(self.cfg, step), None)
        return action[0].float().cpu().numpy()

    def update(self, batch: Batch, step: int) -> dict[str, float]:
        """Augment, encode once, critic step (trains the encoder), actor on detached features, EMA."""
        batch = batch.to(self.device)
        std = scheduled_std(self.cfg, step)
        with torch.no_grad():
            with evaluating(self.encoder):  # a target pass: BatchNorm on its running statistics
                next_h = self._trunk(self.aug(batch.next_obs))
            with autocast(self.device, self.precision):
                next_action = clipped_noise_action(self.actor(next_h), std, self.cfg.std_clip)
            tq1, tq2 = self._q(self.critic_target, self.head_target, next_h, next_action)
            target_q = td_target(batch.reward, batch.discount, torch.min(tq1, tq2))
        with torch.no_grad() if self.frozen else torch.enable_grad():
            h = self._trunk(self.aug(batch.obs))
        q1, q2 = self._q(self.critic, self.encoder.head, h, batch.action)
        critic_loss = ((q1 - target_q) ** 2).mean() + ((q2 - target_q) ** 2).mean()
        # the critic loss trains the encoder: a gradient tap (the oscillation indicator) reads it here
        taps = guarded_step([self.critic_opt], critic_loss, "critic/loss", "a DrQ-v2 update")
        h = h.detach()  # actor must not train the encoder
        with autocast(self.device, self.precision):
            action = clipped_noise_action(self.actor(h), std, self.cfg.std_clip)
        aq1, aq2 = self._q(self.critic, self.encoder.head, h, action)
        actor_loss = -torch.min(aq1, aq2).mean()
        guarded_step([self.actor_opt], actor_loss, "actor/loss", "a DrQ-v2 update")
        soft_update_(self.critic_target, self.critic, self.cfg.critic_tau)
        soft_update_(self.head_target, self.encoder.head, self.cfg.critic_tau)
        return {"critic/loss": critic_loss.item(), "critic/q": q1.mean().item(),
                "critic/target_q": target_q.mean().item(), "actor/loss": actor_loss.item(), "actor/std": std,
                **taps}

    def parts(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "actor": self.actor, "critic": self.critic}

    def target_networks(self) -> dict[str, list[tuple[nn.Module, nn.Module]]]:
        """part -> [(target network, the module it tracks)]: a loaded part is copied into its targets."""
        return {"encoder": [(self.head_target, self.encoder.head)], "critic": [(self.critic_target, self.critic)]}

    def state_dict(self) -> dict:
        return {key: getattr(self, key).state_dict() for key in
                ("encoder", "head_target", "critic", "critic_target", "actor", "critic_opt", "actor_opt")}

    def load_state_dict(self, state: dict) -> None:
        for key, value in state.items():
            getattr(self, key).load_state_dict(value)


def make_drqv2(cfg: DrQv2Config, encoder: nn.Module, obs_shape: tuple, action_space, device,
               objective: nn.Module | None = None, precision: str = "fp32", channels_last: bool = False) -> DrQv2:
    return DrQv2(cfg, encoder, obs_shape, action_space, device, objective, precision, channels_last)
