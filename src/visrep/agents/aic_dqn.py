"""AIC on DQN: the momentum adaptor encoder's adaptors tuned by DQN's TD loss (docs/methods/dqn.md, "AIC on DQN").

The discrete half of the AIC study (Sec. 4.3, Table 1: "AIC (Ours)" on ViZDoom medikit). Eq. 1-2
(f^m, ``encoders/adaptor.py``); Eq. 3-6 with a DQN critic instead of SAC's (``update``: the Huber TD
loss of ``agents/dqn.py``, ``dqn_target`` with double Q and the buffer's n-step returns, trains only the
adaptors beta and the Q head; a target Q head copied every ``target_update_every`` updates); Eq. 7-14
(``representation_update``: AIC's own function, topology distillation from f^m plus the dynamics heads,
which read discrete actions one-hot); Alg. 1 (``train/alternating.py``) drives it exactly as AIC-SAC.
Acting is epsilon-greedy on f^m's Q (``epsilon_at``), evaluation at ``eval_eps`` as DQN.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from visrep import accel
from visrep.agents.aic import AIC, AICConfig
from visrep.agents.dqn import DQNConfig, QHead, dqn_target, epsilon_at, explore
from visrep.agents.networks import adam
from visrep.agents.sac import optimizer_params
from visrep.agents.targets import soft_update_
from visrep.analysis.oscillation import oscillation_metric
from visrep.encoders.adaptor import MomentumAdaptorEncoder
from visrep.encoders.pretrained import encoder_frozen
from visrep.errors import ConfigError, check_finite
from visrep.types import Batch
from visrep.utils import autocast

# the keys each parent config validates (its own __post_init__ runs on them: one set of rules)
DQN_KEYS = ("batch_size", "hidden_dim", "hidden_depth", "lr", "huber_delta", "double_q", "target_update_every",
            "target_tau", "eps_init", "eps_final", "eps_steps", "eval_eps")
AIC_KEYS = ("momentum_tau", "momentum_convention", "momentum_update", "representation_td", "encoder_lr",
            "trans_weight", "distill_eps", "dynamics_hidden_dim", "dynamics_state", "grad_clip", "oscillation_window")


@dataclass(frozen=True)
class AICDQNConfig:
    """DQN's Q head, target and epsilon schedule (``DQNConfig``'s keys and defaults) with AIC's
    representation keys (``AICConfig``'s); ``adaptor_lr`` is beta's rate under the TD loss."""

    name: str = "aic_dqn"
    batch_size: int = 32
    hidden_dim: int = 512
    hidden_depth: int = 1
    lr: float = 1e-4  # the Q head (DQN's)
    adaptor_lr: float = 1e-4  # beta, trained by the TD loss (Eq. 3-4): DQN's rate, as AIC gives beta h_c's
    huber_delta: float = 1.0
    double_q: bool = False  # online argmax on f^m's next state, target value (van Hasselt et al. 2016)
    target_update_every: int = 1000  # TD updates between target Q head updates
    target_tau: float = 1.0  # 1: hard copy (DQN)
    eps_init: float = 1.0
    eps_final: float = 0.05
    eps_steps: int = 25_000  # agent steps of the linear decay
    eval_eps: float = 0.05  # 0: greedy, drawing no random numbers
    td_grad_clip: float = 10.0  # DQN's gradient-norm clip on the TD step; 0: off
    momentum_tau: float = 0.05
    momentum_convention: str = "printed"
    momentum_update: str = "representation_step"
    representation_td: bool = False  # Alg. 1 line 9: a DQN TD step on beta inside each representation step
    encoder_lr: float = 1e-3
    trans_weight: float = 1.0
    distill_eps: float = 1e-3
    dynamics_hidden_dim: int = 1024
    dynamics_state: bool = True
    grad_clip: float = 0.0  # the representation step's clip (AIC's); 0: off
    oscillation_window: int = 0  # > 0: the oscillation indicator of f^o's last conv over T representation steps

    def __post_init__(self) -> None:
        DQNConfig(**{key: getattr(self, key) for key in DQN_KEYS})
        AICConfig(**{key: getattr(self, key) for key in AIC_KEYS})
        if self.adaptor_lr <= 0 or self.td_grad_clip < 0:
            raise ConfigError(f"agent.adaptor_lr={self.adaptor_lr} must be > 0 and agent.td_grad_clip="
                              f"{self.td_grad_clip} >= 0 (0: off)")


def one_hot_actions(action: Tensor, num_actions: int) -> Tensor:
    """Discrete actions (B,) or (B, 1) int -> (B, num_actions) float one-hot rows, the form the
    dynamics heads' (s, a) input takes (Box actions are (B, A) floats already)."""
    return F.one_hot(action.long().view(-1), num_actions).float()


class OneHotActions(nn.Module):
    """Wraps AIC's dynamics heads so that ``loss(z, action, ...)`` reads discrete actions one-hot."""

    def __init__(self, heads: nn.Module, num_actions: int):
        super().__init__()
        self.heads, self.num_actions = heads, num_actions

    def loss(self, z: Tensor, action: Tensor, *args, **kwargs) -> tuple[Tensor, dict[str, float]]:
        return self.heads.loss(z, one_hot_actions(action, self.num_actions), *args, **kwargs)


class AICDQN:
    """Online encoder f^o (``encoder``), momentum adaptor encoder f^m (``momentum``), the Q head
    (``q``, target ``q_target``) on f^m's states, AIC's representation heads (``distillation``,
    ``dynamics``) on f^o's. f^m is the slow network: no encoder target (as AIC's ``_target_q``)."""

    # AIC's policy-agnostic half, shared as AIC's own functions (not copied, not inherited): they read
    # encoder, momentum, distillation, dynamics, inputs, representation_opt, frozen and cfg's AIC keys;
    # representation_td calls this class's _td_step.
    set_encoder_trainable = AIC.set_encoder_trainable
    sync_momentum = AIC.sync_momentum
    representation_update = AIC.representation_update
    _update_momentum = AIC._update_momentum
    _encode = AIC._encode
    _step = AIC._step

    def __init__(self, cfg: AICDQNConfig, encoder: nn.Module, obs_shape: tuple, action_space, device: torch.device,
                 distillation: nn.Module, dynamics: nn.Module, precision: str = "fp32", channels_last: bool = False):
        if not hasattr(action_space, "n"):
            raise ConfigError(f"agent.name=aic_dqn needs Discrete actions, got {action_space}; use agent.name=aic")
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.num_actions = int(action_space.n)
        self.inputs = accel.InputPath(precision, channels_last, obs_shape)
        self.encoder = encoder.to(self.device)
        self.frozen = encoder_frozen(encoder)
        self.momentum = MomentumAdaptorEncoder(self.encoder).to(self.device)
        self.q = QHead(self.momentum.repr_dim, self.num_actions, cfg.hidden_dim, cfg.hidden_depth).to(self.device)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.distillation, self.dynamics = distillation.to(self.device), dynamics.to(self.device)
        self.inputs.place(self.encoder, self.momentum)
        self.q_opt = adam([{"params": list(self.q.parameters())},
                           {"params": list(self.momentum.adaptors.parameters()), "lr": cfg.adaptor_lr}], lr=cfg.lr)
        # every online parameter, frozen or not: Adam skips those without a gradient (as AIC)
        self.representation_opt = adam(list(self.encoder.parameters()) + list(self.distillation.parameters())
                                       + list(self.dynamics.parameters()), lr=cfg.encoder_lr)
        self.oscillation = oscillation_metric(self.encoder, cfg.oscillation_window)  # read by AIC's step
        self.updates = 0

    def _q_values(self, q: nn.Module, z: Tensor) -> Tensor:
        with autocast(self.device, self.precision):
            return q(z).float()

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        """Epsilon-greedy on Q(f^m(obs), .): the policy the TD loss trains."""
        random_action = explore(self.cfg.eval_eps if eval_mode else epsilon_at(self.cfg, step), self.num_actions)
        if random_action is not None:
            return random_action
        obs_t = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        q = self._q_values(self.q, self._encode(self.momentum, obs_t))
        return np.asarray(q.argmax(dim=1)[0].item(), dtype=np.int64)

    # ------------------------------------------------------------------ policy stage (Eq. 3-6, DQN critic)
    def update(self, batch: Batch, step: int) -> dict[str, float]:
        """One TD step: Huber loss of Q(f^m(s))[a] against the target trains beta and the Q head only;
        f^o and theta^m are in no graph here. Then the target Q head's update when due."""
        return self._td_step(batch.to(self.device), step)

    def _td_step(self, batch: Batch, step: int) -> dict[str, float]:
        target_q = self._target_q(batch)
        z = self._encode(self.momentum, batch.obs)  # grad reaches the adaptors only (theta^m: no grad)
        q = self._q_values(self.q, z).gather(1, batch.action.long().view(-1, 1))
        loss = F.huber_loss(q, target_q, delta=self.cfg.huber_delta)
        self._td_optimise(loss)
        self.updates += 1
        if self.updates % self.cfg.target_update_every == 0:
            soft_update_(self.q_target, self.q, self.cfg.target_tau)
        return {"critic/loss": loss.item(), "critic/q": q.mean().item(), "critic/target_q": target_q.mean().item(),
                "explore/epsilon": epsilon_at(self.cfg, step)}

    @torch.no_grad()
    def _target_q(self, batch: Batch) -> Tensor:
        """r + discount Q'(f^m(s'), a*), a* by Q' (DQN) or by the online Q head (double Q), both on f^m."""
        next_z = self._encode(self.momentum, batch.next_obs)
        next_q_online = self._q_values(self.q, next_z) if self.cfg.double_q else None
        return dqn_target(batch.reward, batch.discount, self._q_values(self.q_target, next_z), next_q_online)

    def _td_optimise(self, loss: Tensor) -> None:
        """Gradients for the Q head and beta only; DQN's clip (``td_grad_clip``)."""
        check_finite(loss.item(), "critic/loss", "an AIC-DQN TD update")  # before backward
        self.q_opt.zero_grad(set_to_none=True)
        params = optimizer_params([self.q_opt])
        loss.backward(inputs=params)
        if self.cfg.td_grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(params, self.cfg.td_grad_clip)
        self.q_opt.step()

    # ------------------------------------------------------------------ persistence
    def parts(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "momentum": self.momentum, "critic": self.q,
                "distillation": self.distillation, "dynamics": self.dynamics}

    def target_networks(self) -> dict[str, list[tuple[nn.Module, nn.Module]]]:
        """A loaded online encoder is copied into theta^m too (the adaptors stay as they are)."""
        return {"encoder": [(self.momentum.momentum, self.encoder)], "critic": [(self.q_target, self.q)]}

    MODULES = ("encoder", "momentum", "q", "q_target", "distillation", "dynamics")
    OPTIMIZERS = ("q_opt", "representation_opt")

    def state_dict(self) -> dict:
        state = {key: getattr(self, key).state_dict() for key in self.MODULES + self.OPTIMIZERS}
        state["updates"] = torch.tensor(self.updates)
        return state

    def load_state_dict(self, state: dict) -> None:
        for key in self.MODULES + self.OPTIMIZERS:
            getattr(self, key).load_state_dict(state[key])
        self.updates = int(state["updates"])


def make_aic_dqn(cfg: AICDQNConfig, encoder: nn.Module, obs_shape: tuple, action_space, device,
                 objective: nn.Module | None = None, precision: str = "fp32", channels_last: bool = False) -> AICDQN:
    """AIC-DQN with AIC's representation heads; the dynamics heads take (s, one-hot a) inputs."""
    if objective is not None:
        raise ConfigError("agent=aic_dqn trains f^o with its own objectives (topology distillation + dynamics "
                          "heads); set objective.name=none")
    if not hasattr(action_space, "n"):
        raise ConfigError(f"agent.name=aic_dqn needs Discrete actions, got {action_space}; use agent.name=aic")
    from visrep.objectives.dynamics import DynamicsHeads
    from visrep.objectives.topology import TopologyDistillation

    distillation = TopologyDistillation(encoder.repr_dim, cfg.distill_eps)
    num_actions = int(action_space.n)
    heads = DynamicsHeads(encoder.repr_dim, num_actions, tuple(obs_shape), cfg.dynamics_hidden_dim)
    return AICDQN(cfg, encoder, obs_shape, action_space, device, distillation, OneHotActions(heads, num_actions),
                  precision, channels_last)
