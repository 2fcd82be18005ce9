"""AIC: asymmetric interactive cooperation of a heavy online encoder and a momentum adaptor encoder.

Docs: docs/methods/aic.md. Study: "Stabilizing Visual RL via Asymmetric Interactive Cooperation",
Eq. 1-2 and 7-14 live in the representation part both AIC agents hold (``agents/aic_representation.py``:
f^o, f^m, W, R / P / G and their step, Alg. 1 lines 8-11). This module adds SAC's heads h_c / h_a
(Eq. 3-6) and its TD step, run on f^m inside each representation step (Alg. 1 line 9: trains beta and
the heads) and, in the policy stage, on the encoder the policy reads (``policy_encoder``: the frozen f^o
by default, Sec. 3.4; or f^m). Alg. 1's schedule is ``train/alternating.py``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from visrep.agents import aic_representation
from visrep.agents.aic_representation import AICRepresentation, HoldsRepresentation
from visrep.agents.networks import SquashedGaussianActor, TwinQ, actor_alpha_losses, adam, evaluating
from visrep.agents.targets import soft_td_target, soft_update_
from visrep.errors import ConfigError, check_sizes
from visrep.step import guarded_step
from visrep.types import Batch
from visrep.utils import autocast


@dataclass(frozen=True)
class AICConfig:
    """SAC heads and rates as ``SACConfig``; tau 0.05 and Adam everywhere (AIC Sec. 4); the representation
    part's keys (``aic_representation.KEYS``) with the paper's readings as defaults (docs/methods/aic.md)."""
    # where update() reports its batch-mean Q and critic loss: the divergence guard reads them (train/divergence.py)
    value_keys: ClassVar[tuple[str, str]] = ("critic/q", "critic/loss")

    name: str = "aic"
    batch_size: int = 128
    hidden_dim: int = 1024
    hidden_depth: int = 2  # h_c and h_a are 3-layer MLPs (Sec. 3.2): two hidden layers + output
    critic_lr: float = 1e-3  # h_c
    adaptor_lr: float = 1e-3  # beta, trained by the critic loss (Eq. 3-4)
    actor_lr: float = 1e-3  # h_a
    alpha_lr: float = 1e-4
    alpha_beta1: float = 0.5
    init_temperature: float = 0.1
    target_entropy: float | None = None  # None: -|A|
    critic_tau: float = 0.01  # the target critic Q-bar of Eq. 5 (usual convention: weight of the source)
    critic_target_update_every: int = 2
    actor_update_every: int = 2
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    momentum_tau: float = 0.05  # Eq. 2's tau (Sec. 4)
    momentum_convention: str = "printed"  # printed: m <- tau m + (1 - tau) o; usual: m <- (1 - tau) m + tau o
    momentum_update: str = "representation_step"  # Alg. 1 line 8: each representation step; stage: sync_momentum()
    representation_td: bool = True  # Alg. 1 line 9: a TD step on beta (and h_c, h_a) in each representation step
    policy_encoder: str = "online"  # the policy acts on / the policy stage trains on: online (frozen f^o) | momentum
    encoder_lr: float = 1e-3  # f^o, W and the dynamics heads (Eq. 14)
    trans_weight: float = 1.0  # weight of L_trans in Eq. 14; 0 is the "AIC w/o L_trans" ablation
    reward_weight: float = 1.0  # Eq. 14's weights (the paper: unweighted)
    state_weight: float = 1.0
    dec_weight: float = 1.0
    reward_scale: float = 1.0  # R regresses reward_scale * r_t (the paper: 1)
    distill_eps: float = 1e-3  # Eq. 11's loose factor epsilon
    dynamics_hidden_dim: int = 1024
    dynamics_state: bool = True  # include L_state (P's latent next-state term of Eq. 12)
    target_bn: str = "batch"  # BatchNorm of the teacher f^m and of P's target: batch (the student's mode) | running
    grad_clip: float = 0.0  # the representation step's clip; 0: off
    term_grad_every: int = 10  # log ||dL_term/ds^o|| per Eq. 14 term every N representation steps; 0: off
    oscillation_window: int = 0  # > 0: the oscillation indicator of f^o's last conv over T representation steps

    def __post_init__(self) -> None:
        check_sizes(self, "agent", ("batch_size", "hidden_dim", "hidden_depth", "critic_target_update_every",
                                    "actor_update_every"))
        aic_representation.check_keys(self)


class AIC(HoldsRepresentation):
    """The representation part ``rep`` (f^o ``encoder``, f^m ``momentum``, ``distillation``, ``dynamics``)
    and SAC's heads h_c (``critic``) / h_a (``actor``), which read f^m in the representation step's TD
    step (Alg. 1 line 9) and ``rep.policy_encoder`` in the policy stage and when acting."""

    def __init__(self, cfg: AICConfig, encoder: nn.Module, obs_shape: tuple, action_space, device: torch.device,
                 distillation: nn.Module, dynamics: nn.Module, precision: str = "fp32", channels_last: bool = False):
        if not hasattr(action_space, "shape") or len(action_space.shape) != 1:
            raise ConfigError(f"agent=aic needs a Box action space, got {action_space}; "
                              "discrete AIC (DQN heads) is a separate agent")
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.action_dim = int(np.prod(action_space.shape))
        self.rep = AICRepresentation(cfg, encoder, obs_shape, device, distillation, dynamics, precision,
                                     channels_last)
        repr_dim = self.momentum.repr_dim
        self.critic = TwinQ(repr_dim, self.action_dim, cfg.hidden_dim, cfg.hidden_depth).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor = SquashedGaussianActor(nn.Identity(), repr_dim, self.action_dim, cfg.hidden_dim,
                                           cfg.hidden_depth, cfg.log_std_min, cfg.log_std_max).to(self.device)
        self.log_alpha = torch.tensor(float(np.log(cfg.init_temperature)), device=self.device, requires_grad=True)
        self.target_entropy = -float(self.action_dim) if cfg.target_entropy is None else cfg.target_entropy
        self.td_updates = 0  # TD steps so far: the actor / target cadence counts these
        self.critic_opt = adam([{"params": list(self.critic.parameters())},
                                {"params": list(self.momentum.adaptors.parameters()), "lr": cfg.adaptor_lr}],
                               lr=cfg.critic_lr)
        self.actor_opt = adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.alpha_opt = adam([self.log_alpha], lr=cfg.alpha_lr, betas=(cfg.alpha_beta1, 0.999))

    @property
    def alpha(self) -> Tensor:
        return self.log_alpha.exp()

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        """h_a on the policy encoder's state (f^o frozen by default; f^m with ``policy_encoder=momentum``)."""
        obs_t = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        encoder = self.rep.policy_encoder
        with evaluating(self.actor, encoder), autocast(self.device, self.precision):
            z = self._encode(encoder, obs_t)
            action = torch.tanh(self.actor(z)[0]) if eval_mode else self.actor.sample(z)[0]
        return action[0].float().cpu().numpy()

    @torch.no_grad()
    def probe(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """(states, greedy actions) of the policy on a fixed batch: the features the policy reads and
        tanh of the actor's mean (the loop's drift columns across a representation stage)."""
        encoder = self.rep.policy_encoder
        with evaluating(self.actor, encoder):
            z = self._encode(encoder, obs.to(self.device))
            with autocast(self.device, self.precision):
                action = torch.tanh(self.actor(z)[0]).float()
        return z, action

    # ------------------------------------------------------------------ policy stage (Eq. 3-6)
    def update(self, batch: Batch, step: int) -> dict[str, float]:
        """One TD step on the policy encoder's states: with the frozen f^o (default) it trains h_c, h_a
        and alpha; with ``policy_encoder=momentum`` also beta. f^o and theta^m are in no graph here."""
        return self._td_step(batch.to(self.device), step, self.rep.policy_encoder)

    def _td_step(self, batch: Batch, step: int, encoder: nn.Module) -> dict[str, float]:
        """Eq. 4-6 with states from ``encoder``: f^m (grad reaches the adaptors only) or the frozen f^o
        (no grad: the heads only)."""
        target_q = self._target_q(batch, encoder)
        with torch.no_grad() if encoder is self.encoder else torch.enable_grad(), evaluating(encoder):
            z = self._encode(encoder, batch.obs)
        q1, q2 = self._q(self.critic, z, batch.action)
        critic_loss = ((q1 - target_q) ** 2 + (q2 - target_q) ** 2).mean()  # Eq. 4, both critics
        self._step([self.critic_opt], critic_loss, "critic/loss")
        metrics = {"critic/loss": critic_loss.item(), "critic/q": q1.mean().item(),
                   "critic/target_q": target_q.mean().item()}
        # the cadence counts TD steps, not env steps: a greedy policy stage runs all its updates at one
        # env step, where `step % 2` would update the actor and target every time or never
        index, self.td_updates = self.td_updates, self.td_updates + 1
        if index % self.cfg.actor_update_every == 0:
            metrics.update(self._update_actor_and_alpha(z.detach()))  # the actor must not train beta
        if index % self.cfg.critic_target_update_every == 0:
            soft_update_(self.critic_target, self.critic, self.cfg.critic_tau)
        return metrics

    @torch.no_grad()
    def _target_q(self, batch: Batch, encoder: nn.Module) -> Tensor:
        """Eq. 5 on ``encoder``'s next states: f^m is itself the slow network and the policy stage's f^o
        is frozen, so neither has a separate encoder target."""
        with evaluating(encoder):
            next_z = self._encode(encoder, batch.next_obs)
        with autocast(self.device, self.precision):
            next_action, next_log_prob, _ = self.actor.sample(next_z)
        tq1, tq2 = self._q(self.critic_target, next_z, next_action)
        return soft_td_target(batch.reward, batch.discount, tq1, tq2, next_log_prob.float(), self.alpha)

    def _update_actor_and_alpha(self, z: Tensor) -> dict[str, float]:
        with autocast(self.device, self.precision):
            action, log_prob, _ = self.actor.sample(z)
        q1, q2 = self._q(self.critic, z, action)
        actor_loss, alpha_loss = actor_alpha_losses(log_prob.float(), q1, q2, self.log_alpha, self.target_entropy)
        self._step([self.actor_opt], actor_loss, "actor/loss")
        self._step([self.alpha_opt], alpha_loss, "alpha/loss")
        return {"actor/loss": actor_loss.item(), "actor/entropy": -log_prob.mean().item(),
                "alpha/value": self.alpha.item(), "alpha/loss": alpha_loss.item()}

    def _q(self, critic: nn.Module, z: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        with autocast(self.device, self.precision):
            q1, q2 = critic(z, action)
        return q1.float(), q2.float()

    def _step(self, optimizers: list, loss: Tensor, name: str) -> None:
        guarded_step(optimizers, loss, name, "an AIC update")

    # ------------------------------------------------------------------ representation stage (Eq. 7-14)
    def representation_update(self, batch: Batch, step: int) -> dict[str, float]:
        """Alg. 1 lines 8-11 (``AICRepresentation.update``), line 9 being this agent's TD step on f^m."""
        return self.rep.update(batch.to(self.device), step, self._td_step)

    # ------------------------------------------------------------------ persistence
    def parts(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "momentum": self.momentum, "actor": self.actor, "critic": self.critic,
                "distillation": self.distillation, "dynamics": self.dynamics}

    def target_networks(self) -> dict[str, list[tuple[nn.Module, nn.Module]]]:
        """A loaded online encoder is copied into theta^m too (the adaptors stay as they are)."""
        return {"encoder": [(self.momentum.momentum, self.encoder)], "critic": [(self.critic_target, self.critic)]}

    def transferable_tensors(self) -> dict[str, Tensor]:
        return {"log_alpha": self.log_alpha}

    MODULES = ("critic", "critic_target", "actor")
    OPTIMIZERS = ("critic_opt", "actor_opt", "alpha_opt")

    def state_dict(self) -> dict:
        state = self.rep.state_dict()
        state.update({key: getattr(self, key).state_dict() for key in self.MODULES + self.OPTIMIZERS})
        state["log_alpha"] = self.log_alpha.detach().clone()
        state["td_updates"] = self.td_updates
        return state

    def load_state_dict(self, state: dict) -> None:
        self.rep.load_state_dict(state)
        for key in self.MODULES + self.OPTIMIZERS:
            getattr(self, key).load_state_dict(state[key])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.td_updates = int(state.get("td_updates", 0))  # checkpoints before the counter: restart the cadence


def make_aic(cfg: AICConfig, encoder: nn.Module, obs_shape: tuple, action_space, device,
             objective: nn.Module | None = None, precision: str = "fp32", channels_last: bool = False) -> AIC:
    """AIC with its own representation heads (``aic_representation.build_heads``)."""
    if objective is not None:
        raise ConfigError("agent=aic trains f^o with its own objectives (topology distillation + dynamics "
                          "heads); set objective.name=none")
    distillation, dynamics = aic_representation.build_heads(cfg, encoder, int(np.prod(action_space.shape)),
                                                            obs_shape)
    return AIC(cfg, encoder, obs_shape, action_space, device, distillation, dynamics, precision, channels_last)
