"""AIC: asymmetric interactive cooperation of a heavy online encoder and a momentum adaptor encoder.

Docs: docs/methods/aic.md. Study: "Stabilizing Visual RL via Asymmetric Interactive Cooperation",
Eq. 1-2 (f^m, ``encoders/adaptor.py``), Eq. 3-6 (``update``: SAC's TD losses train only the adaptors
beta and the heads h_c / h_a), Eq. 7-14 (``representation_update``: topology distillation from f^m
plus the dynamics heads train the online encoder f^o, the adaptors frozen), Alg. 1 (the alternating
loop, ``train/alternating.py``, calls the two updates stage by stage).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from visrep import accel
from visrep.agents.networks import SquashedGaussianActor, TwinQ, actor_alpha_losses, adam, evaluating
from visrep.agents.sac import optimizer_params
from visrep.agents.targets import soft_td_target, soft_update_
from visrep.analysis.oscillation import oscillation_metric
from visrep.encoders.adaptor import MomentumAdaptorEncoder, momentum_source_weight
from visrep.encoders.pretrained import encoder_frozen, set_trainable_
from visrep.errors import ConfigError, check_finite, check_sizes
from visrep.types import Batch
from visrep.utils import autocast

MOMENTUM_UPDATES = ("representation_step", "stage")


@dataclass(frozen=True)
class AICConfig:
    """SAC heads and rates as ``SACConfig``; tau 0.05 and Adam everywhere (AIC Sec. 4)."""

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
    representation_td: bool = False  # Alg. 1 line 9: a TD step on beta inside each representation step too
    encoder_lr: float = 1e-3  # f^o, W and the dynamics heads (Eq. 14)
    trans_weight: float = 1.0  # weight of L_trans in Eq. 14; 0 is the "AIC w/o L_trans" ablation
    distill_eps: float = 1e-3  # Eq. 11's loose factor epsilon
    dynamics_hidden_dim: int = 1024
    dynamics_state: bool = True  # include L_state (P's latent next-state term of Eq. 12)
    grad_clip: float = 0.0  # 0: off
    oscillation_window: int = 0  # > 0: the oscillation indicator of f^o's last conv over T representation steps

    def __post_init__(self) -> None:
        check_sizes(self, "agent", ("batch_size", "hidden_dim", "hidden_depth", "critic_target_update_every",
                                    "actor_update_every"))
        check_sizes(self, "agent", ("oscillation_window",), minimum=0)
        momentum_source_weight(self.momentum_tau, self.momentum_convention)  # validates both
        if self.momentum_update not in MOMENTUM_UPDATES:
            raise ConfigError(f"agent.momentum_update={self.momentum_update!r} is not valid; choose one of: "
                              f"{', '.join(MOMENTUM_UPDATES)}")
        if self.trans_weight < 0:
            raise ConfigError(f"agent.trans_weight={self.trans_weight} must be >= 0 (0 drops L_trans)")
        if self.actor_update_every < 1 or self.critic_target_update_every < 1:
            raise ConfigError("agent.actor_update_every and agent.critic_target_update_every must be >= 1")


class AIC:
    """Online encoder f^o (``encoder``), momentum adaptor encoder f^m (``momentum``), SAC heads h_c
    (``critic``) / h_a (``actor``) on f^m's states, and the representation heads (``distillation``:
    W of Eq. 10; ``dynamics``: R, P, G of Eq. 12-13) on f^o's."""

    def __init__(self, cfg: AICConfig, encoder: nn.Module, obs_shape: tuple, action_space, device: torch.device,
                 distillation: nn.Module, dynamics: nn.Module, precision: str = "fp32", channels_last: bool = False):
        if not hasattr(action_space, "shape") or len(action_space.shape) != 1:
            raise ConfigError(f"agent=aic needs a Box action space, got {action_space}; "
                              "discrete AIC (DQN heads) is a separate agent")
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.action_dim = int(np.prod(action_space.shape))
        self.inputs = accel.InputPath(precision, channels_last, obs_shape)
        self.encoder = encoder.to(self.device)
        self.frozen = encoder_frozen(encoder)
        self.momentum = MomentumAdaptorEncoder(self.encoder).to(self.device)
        repr_dim = self.momentum.repr_dim
        self.critic = TwinQ(repr_dim, self.action_dim, cfg.hidden_dim, cfg.hidden_depth).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor = SquashedGaussianActor(nn.Identity(), repr_dim, self.action_dim, cfg.hidden_dim,
                                           cfg.hidden_depth, cfg.log_std_min, cfg.log_std_max).to(self.device)
        self.log_alpha = torch.tensor(float(np.log(cfg.init_temperature)), device=self.device, requires_grad=True)
        self.target_entropy = -float(self.action_dim) if cfg.target_entropy is None else cfg.target_entropy
        self.td_updates = 0  # TD steps so far: the actor / target cadence counts these
        self.distillation, self.dynamics = distillation.to(self.device), dynamics.to(self.device)
        self.inputs.place(self.encoder, self.momentum)
        self.critic_opt = adam([{"params": list(self.critic.parameters())},
                                {"params": list(self.momentum.adaptors.parameters()), "lr": cfg.adaptor_lr}],
                               lr=cfg.critic_lr)
        self.actor_opt = adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.alpha_opt = adam([self.log_alpha], lr=cfg.alpha_lr, betas=(cfg.alpha_beta1, 0.999))
        # every online parameter, frozen or not: Adam skips those without a gradient (as SAC's critic_opt)
        self.representation_opt = adam(list(self.encoder.parameters()) + list(self.distillation.parameters())
                                       + list(self.dynamics.parameters()), lr=cfg.encoder_lr)
        # f^o is the encoder the representation loss trains (the TD loss moves only the adaptors)
        self.oscillation = oscillation_metric(self.encoder, cfg.oscillation_window)

    @property
    def alpha(self) -> Tensor:
        return self.log_alpha.exp()

    def set_encoder_trainable(self, trainable: bool) -> None:
        """Freeze (policy stage) or unfreeze (representation stage) the online encoder f^o."""
        set_trainable_(self.encoder, trainable)
        self.frozen = encoder_frozen(self.encoder)

    def sync_momentum(self) -> bool:
        """Eq. 2 at a stage boundary: one EMA step of theta^m towards theta^o when
        ``momentum_update="stage"`` (returns True); with ``"representation_step"`` the EMA already ran
        in every representation step and this does nothing (False). The loop calls it after each
        representation stage either way."""
        if self.cfg.momentum_update != "stage":
            return False
        self._update_momentum()
        return True

    def _update_momentum(self) -> float:
        return self.momentum.update_momentum(self.encoder, self.cfg.momentum_tau, self.cfg.momentum_convention)

    def _encode(self, encoder: nn.Module, obs: Tensor) -> Tensor:
        with autocast(self.device, self.precision):
            return encoder(self.inputs(obs)).float()

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        """h_a on f^m's state: the policy the TD losses train (Eq. 6)."""
        obs_t = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        with evaluating(self.actor), autocast(self.device, self.precision):
            z = self._encode(self.momentum, obs_t)
            action = torch.tanh(self.actor(z)[0]) if eval_mode else self.actor.sample(z)[0]
        return action[0].float().cpu().numpy()

    # ------------------------------------------------------------------ policy stage (Eq. 3-6)
    def update(self, batch: Batch, step: int) -> dict[str, float]:
        """One TD step: critic loss on f^m's states trains beta and h_c, the actor (on detached states)
        h_a, then the target critic's EMA. f^o and theta^m are not in any graph here."""
        return self._td_step(batch.to(self.device), step)

    def _td_step(self, batch: Batch, step: int) -> dict[str, float]:
        target_q = self._target_q(batch)
        z = self._encode(self.momentum, batch.obs)  # grad reaches the adaptors only (theta^m: no grad)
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
    def _target_q(self, batch: Batch) -> Tensor:
        """Eq. 5 on f^m's next states (f^m is itself the slow network: no separate encoder target)."""
        next_z = self._encode(self.momentum, batch.next_obs)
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

    # ------------------------------------------------------------------ representation stage (Eq. 7-14)
    def representation_update(self, batch: Batch, step: int) -> dict[str, float]:
        """Alg. 1 lines 8-11: EMA of theta^m (``momentum_update="representation_step"``), optionally a TD
        step on beta (``representation_td``), then one step of L_encoder = L_trans + L_dynamic + L_dec
        (Eq. 14) on f^o, W and the dynamics heads; f^m (teacher) and the SAC heads are frozen here."""
        if self.frozen:
            raise RuntimeError("AIC representation_update with the online encoder frozen; call "
                               "agent.set_encoder_trainable(True) before a representation stage")
        batch, metrics = batch.to(self.device), {}
        if self.cfg.momentum_update == "representation_step":
            metrics["momentum/source_weight"] = self._update_momentum()
        if self.cfg.representation_td:
            metrics.update(self._td_step(batch, step))
        obs = self.inputs.shared(batch.obs)  # read by f^o and by the teacher f^m
        z = self._encode(self.encoder, obs)
        with torch.no_grad(), evaluating(self.encoder):
            next_z = self._encode(self.encoder, batch.next_obs)  # P's target s^o_{t+1}: stop-gradient
        with autocast(self.device, self.precision):  # the heads return fp32 losses
            loss, dyn_metrics = self.dynamics.loss(z, batch.action, batch.reward, next_z, batch.next_obs,
                                                   transition=self.cfg.dynamics_state)
        metrics.update(dyn_metrics)
        if self.cfg.trans_weight > 0:
            with torch.no_grad():
                z_teacher = self._encode(self.momentum, obs)
            with autocast(self.device, self.precision):
                trans_loss, trans_metrics = self.distillation.loss(z, z_teacher)
            loss = loss + self.cfg.trans_weight * trans_loss
            metrics.update(trans_metrics)
            metrics["representation/trans"] = trans_loss.item()
        self._step([self.representation_opt], loss, "representation/loss",
                   before_step=lambda: metrics.update(self.oscillation()))  # f^o's gradient, before clipping
        metrics["representation/loss"] = loss.item()
        return metrics

    def _step(self, optimizers: list, loss: Tensor, name: str, before_step=None) -> None:
        """Gradients for these optimizers' parameters only (the actor loss runs through h_c, which it
        must not train); ``before_step`` sees the gradients before clipping."""
        check_finite(loss.item(), name, "an AIC update")  # before backward: no non-finite gradient lands
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        params = optimizer_params(optimizers)
        loss.backward(inputs=params)
        if before_step is not None:
            before_step()
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(params, self.cfg.grad_clip)
        for opt in optimizers:
            opt.step()

    # ------------------------------------------------------------------ persistence
    def parts(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "momentum": self.momentum, "actor": self.actor, "critic": self.critic,
                "distillation": self.distillation, "dynamics": self.dynamics}

    def target_networks(self) -> dict[str, list[tuple[nn.Module, nn.Module]]]:
        """A loaded online encoder is copied into theta^m too (the adaptors stay as they are)."""
        return {"encoder": [(self.momentum.momentum, self.encoder)], "critic": [(self.critic_target, self.critic)]}

    def transferable_tensors(self) -> dict[str, Tensor]:
        return {"log_alpha": self.log_alpha}

    MODULES = ("encoder", "momentum", "critic", "critic_target", "actor", "distillation", "dynamics")
    OPTIMIZERS = ("critic_opt", "actor_opt", "alpha_opt", "representation_opt")

    def state_dict(self) -> dict:
        state = {key: getattr(self, key).state_dict() for key in self.MODULES + self.OPTIMIZERS}
        state["log_alpha"] = self.log_alpha.detach().clone()
        state["td_updates"] = self.td_updates
        return state

    def load_state_dict(self, state: dict) -> None:
        for key in self.MODULES + self.OPTIMIZERS:
            getattr(self, key).load_state_dict(state[key])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.td_updates = int(state.get("td_updates", 0))  # checkpoints before the counter: restart the cadence


def make_aic(cfg: AICConfig, encoder: nn.Module, obs_shape: tuple, action_space, device,
             objective: nn.Module | None = None, precision: str = "fp32", channels_last: bool = False) -> AIC:
    """AIC with its own representation heads: topology distillation (Eq. 7-11) and the dynamics heads
    (Eq. 12-13), imported here so that building any other agent never imports them."""
    if objective is not None:
        raise ConfigError("agent=aic trains f^o with its own objectives (topology distillation + dynamics "
                          "heads); set objective.name=none")
    from visrep.objectives.dynamics import DynamicsHeads
    from visrep.objectives.topology import TopologyDistillation

    distillation = TopologyDistillation(encoder.repr_dim, cfg.distill_eps)
    dynamics = DynamicsHeads(encoder.repr_dim, int(np.prod(action_space.shape)), tuple(obs_shape),
                             cfg.dynamics_hidden_dim)
    return AIC(cfg, encoder, obs_shape, action_space, device, distillation, dynamics, precision, channels_last)
