"""AIC on DQN: the momentum adaptor encoder's adaptors tuned by DQN's TD loss (docs/methods/dqn.md, "AIC on DQN").

The discrete half of the AIC study (Sec. 4.3, Table 1: "AIC (Ours)" on ViZDoom medikit). It holds the
same representation part as AIC-SAC (``agents/aic_representation.py``: f^o, f^m, W, R / P / G, Alg. 1
lines 8-11, the dynamics heads reading discrete actions one-hot) and a DQN Q head (a 3-layer MLP, as
AIC's heads) in place of SAC's: the Huber TD loss of ``agents/dqn.py``, ``dqn_target`` with double Q
and the buffer's n-step returns, a target Q head copied every ``target_update_every`` updates. The TD
step runs on f^m in each representation step (Alg. 1 line 9: beta and the Q head) and, in the policy
stage, on ``policy_encoder`` (the frozen f^o by default, Sec. 3.4). Neither encoder has a separate
target network: f^m is the slow network and the policy stage's f^o is frozen (DQN's encoder target
has no counterpart to follow). Acting is epsilon-greedy on the policy encoder's Q, evaluation at
``eval_eps`` as DQN.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from visrep.agents import aic_representation
from visrep.agents.aic_representation import AICRepresentation, HoldsRepresentation
from visrep.agents.dqn import DQNConfig, QHead, dqn_target, epsilon_at, explore
from visrep.agents.networks import adam, evaluating
from visrep.agents.targets import soft_update_
from visrep.errors import ConfigError
from visrep.step import guarded_step
from visrep.types import Batch
from visrep.utils import autocast

# the keys DQNConfig validates (its own __post_init__ runs on them: one set of rules)
DQN_KEYS = ("batch_size", "hidden_dim", "hidden_depth", "lr", "huber_delta", "double_q", "target_update_every",
            "target_tau", "eps_init", "eps_final", "eps_steps", "eval_eps")


@dataclass(frozen=True)
class AICDQNConfig:
    """DQN's Q head, target and epsilon schedule (``DQNConfig``'s keys and defaults) with AIC's
    representation keys (``AICConfig``'s); ``adaptor_lr`` is beta's rate under the TD loss."""
    # where update() reports its batch-mean Q and critic loss: the divergence guard reads them (train/divergence.py)
    value_keys: ClassVar[tuple[str, str]] = ("critic/q", "critic/loss")

    name: str = "aic_dqn"
    batch_size: int = 32
    hidden_dim: int = 512
    hidden_depth: int = 2  # a 3-layer MLP, as AIC's heads (Sec. 3.2: "Both two heads are implemented by 3-layer MLPs")
    lr: float = 1e-4  # the Q head (DQN's)
    adaptor_lr: float = 1e-4  # beta, trained by the TD loss (Eq. 3-4): DQN's rate, as AIC gives beta h_c's
    huber_delta: float = 1.0
    double_q: bool = False  # online argmax on the next state, target value (van Hasselt et al. 2016)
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
    representation_td: bool = True  # Alg. 1 line 9: a DQN TD step on beta (and the Q head) in each representation step
    policy_encoder: str = "online"  # online (the frozen f^o, Sec. 3.4) | momentum (f^m)
    encoder_lr: float = 1e-3
    trans_weight: float = 1.0
    reward_weight: float = 1.0
    state_weight: float = 1.0
    dec_weight: float = 1.0
    reward_scale: float = 1.0
    distill_eps: float = 1e-3
    dynamics_hidden_dim: int = 1024
    dynamics_state: bool = True
    target_bn: str = "batch"
    grad_clip: float = 0.0  # the representation step's clip (AIC's); 0: off
    term_grad_every: int = 10
    oscillation_window: int = 0  # > 0: the oscillation indicator of f^o's last conv over T representation steps

    def __post_init__(self) -> None:
        DQNConfig(**{key: getattr(self, key) for key in DQN_KEYS})
        aic_representation.check_keys(self)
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

    def terms(self, z: Tensor, action: Tensor, *args, **kwargs) -> dict[str, Tensor]:
        return self.heads.terms(z, one_hot_actions(action, self.num_actions), *args, **kwargs)


class AICDQN(HoldsRepresentation):
    """The representation part ``rep`` (as AIC's) and the Q head (``q``, target ``q_target``), which reads
    f^m in the representation step's TD step and ``rep.policy_encoder`` in the policy stage and when acting."""

    def __init__(self, cfg: AICDQNConfig, encoder: nn.Module, obs_shape: tuple, action_space, device: torch.device,
                 distillation: nn.Module, dynamics: nn.Module, precision: str = "fp32", channels_last: bool = False):
        if not hasattr(action_space, "n"):
            raise ConfigError(f"agent.name=aic_dqn needs Discrete actions, got {action_space}; use agent.name=aic")
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.num_actions = int(action_space.n)
        self.rep = AICRepresentation(cfg, encoder, obs_shape, device, distillation, dynamics, precision,
                                     channels_last)
        self.q = QHead(self.momentum.repr_dim, self.num_actions, cfg.hidden_dim, cfg.hidden_depth).to(self.device)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.q_opt = adam([{"params": list(self.q.parameters())},
                           {"params": list(self.momentum.adaptors.parameters()), "lr": cfg.adaptor_lr}], lr=cfg.lr)
        self.updates = 0

    def _q_values(self, q: nn.Module, z: Tensor) -> Tensor:
        with autocast(self.device, self.precision):
            return q(z).float()

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        """Epsilon-greedy on Q(policy encoder(obs), .)."""
        random_action = explore(self.cfg.eval_eps if eval_mode else epsilon_at(self.cfg, step), self.num_actions)
        if random_action is not None:
            return random_action
        obs_t = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        encoder = self.rep.policy_encoder
        with evaluating(encoder):
            q = self._q_values(self.q, self._encode(encoder, obs_t))
        return np.asarray(q.argmax(dim=1)[0].item(), dtype=np.int64)

    @torch.no_grad()
    def probe(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """(states, greedy actions) of the policy on a fixed batch (the loop's drift columns)."""
        encoder = self.rep.policy_encoder
        with evaluating(encoder):
            z = self._encode(encoder, obs.to(self.device))
        return z, self._q_values(self.q, z).argmax(dim=1)

    # ------------------------------------------------------------------ policy stage (Eq. 3-6, DQN critic)
    def update(self, batch: Batch, step: int) -> dict[str, float]:
        """One TD step on the policy encoder's states (the frozen f^o: the Q head only; f^m: also beta),
        then the target Q head's update when due."""
        return self._td_step(batch.to(self.device), step, self.rep.policy_encoder)

    def _td_step(self, batch: Batch, step: int, encoder: nn.Module) -> dict[str, float]:
        target_q = self._target_q(batch, encoder)
        with torch.no_grad() if encoder is self.encoder else torch.enable_grad(), evaluating(encoder):
            z = self._encode(encoder, batch.obs)  # f^m: grad reaches the adaptors only (theta^m: no grad)
        q = self._q_values(self.q, z).gather(1, batch.action.long().view(-1, 1))
        loss = F.huber_loss(q, target_q, delta=self.cfg.huber_delta)
        guarded_step([self.q_opt], loss, "critic/loss", "an AIC-DQN TD update", self.cfg.td_grad_clip)
        self.updates += 1
        if self.updates % self.cfg.target_update_every == 0:
            soft_update_(self.q_target, self.q, self.cfg.target_tau)
        return {"critic/loss": loss.item(), "critic/q": q.mean().item(), "critic/target_q": target_q.mean().item(),
                "explore/epsilon": epsilon_at(self.cfg, step)}

    @torch.no_grad()
    def _target_q(self, batch: Batch, encoder: nn.Module) -> Tensor:
        """r + discount Q'(s', a*), a* by Q' (DQN) or by the online Q head (double Q), s' from ``encoder``."""
        with evaluating(encoder):
            next_z = self._encode(encoder, batch.next_obs)
        next_q_online = self._q_values(self.q, next_z) if self.cfg.double_q else None
        return dqn_target(batch.reward, batch.discount, self._q_values(self.q_target, next_z), next_q_online)

    # ------------------------------------------------------------------ representation stage (Eq. 7-14)
    def representation_update(self, batch: Batch, step: int) -> dict[str, float]:
        """Alg. 1 lines 8-11 (``AICRepresentation.update``), line 9 being this agent's DQN TD step on f^m."""
        return self.rep.update(batch.to(self.device), step, self._td_step)

    # ------------------------------------------------------------------ persistence
    def parts(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "momentum": self.momentum, "critic": self.q,
                "distillation": self.distillation, "dynamics": self.dynamics}

    def target_networks(self) -> dict[str, list[tuple[nn.Module, nn.Module]]]:
        """A loaded online encoder is copied into theta^m too (the adaptors stay as they are)."""
        return {"encoder": [(self.momentum.momentum, self.encoder)], "critic": [(self.q_target, self.q)]}

    MODULES = ("q", "q_target")
    OPTIMIZERS = ("q_opt",)

    def state_dict(self) -> dict:
        state = self.rep.state_dict()
        state.update({key: getattr(self, key).state_dict() for key in self.MODULES + self.OPTIMIZERS})
        state["updates"] = torch.tensor(self.updates)
        return state

    def load_state_dict(self, state: dict) -> None:
        self.rep.load_state_dict(state)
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
    num_actions = int(action_space.n)
    distillation, heads = aic_representation.build_heads(cfg, encoder, num_actions, obs_shape)
    return AICDQN(cfg, encoder, obs_shape, action_space, device, distillation, OneHotActions(heads, num_actions),
                  precision, channels_last)
