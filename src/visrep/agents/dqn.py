"""DQN for any encoder, with DrQ, SVEA, CURL and DeepMDP by composition (docs/methods/dqn.md).

Mnih et al. 2015 (DQN: target network, epsilon-greedy, Huber loss, Sec. Methods); van Hasselt et al.
2016 (double Q, Eq. 4); n-step returns come from the replay buffer (Sutton & Barto Eq. 7.1);
Kostrikov et al. 2020 (DrQ: shift, target averaged over K, loss over M augmentations, their Atari DQN);
Hansen et al. 2021 (SVEA, Eq. 10, on the Q loss); CURL and DeepMDP are objectives whose loss is added to
the TD loss on the same z (the AIC study's Table 1 baselines, Sec. 4.3).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from visrep import accel
from visrep.agents.augmentation import (
    AGENT_AUGMENTS,
    agent_augment,
    augments_target,
    check_target_augment,
    critic_views,
    repeat,
)
from visrep.agents.networks import adam, evaluating, mlp
from visrep.agents.targets import soft_update_, td_target
from visrep.encoders.pretrained import encoder_frozen, set_trainable_
from visrep.errors import ConfigError, check_sizes
from visrep.objectives.step import load_objective_state, objective_state
from visrep.step import guarded_step
from visrep.types import Batch
from visrep.utils import autocast


@dataclass(frozen=True)
class DQNConfig:
    """Defaults: Nature DQN's (Huber delta 1, eps 1 -> 0.05, eval eps 0.05, hard target copies) at a
    smaller scale (lr 1e-4, target copy every 1,000 updates, batch 32, one 512-unit hidden layer)."""
    # where update() reports its batch-mean Q and critic loss: the divergence guard reads them (train/divergence.py)
    value_keys: ClassVar[tuple[str, str]] = ("critic/q", "critic/loss")

    name: str = "dqn"
    batch_size: int = 32
    hidden_dim: int = 512
    hidden_depth: int = 1
    lr: float = 1e-4
    huber_delta: float = 1.0
    double_q: bool = False  # van Hasselt et al. 2016: online argmax, target value
    target_update_every: int = 1000  # updates between target updates
    target_tau: float = 1.0  # 1: hard copy (DQN); < 1: Polyak averaging every target_update_every updates
    eps_init: float = 1.0
    eps_final: float = 0.05
    eps_steps: int = 25_000  # agent steps (env frames / action_repeat) of the linear decay
    eval_eps: float = 0.05  # Nature DQN's evaluation epsilon; 0: greedy, drawing no random numbers
    augment: str = "none"  # shift: DrQ
    augment_pad: int = 4
    k_target: int = 1  # DrQ K: target averaged over K augmentations of next_obs
    m_q: int = 1  # DrQ M: loss averaged over M augmentations of obs
    svea: bool = False  # SVEA Eq. 10 on the Q loss: [aug(s), svea_aug(aug(s))] against the unaugmented target
    target_augment: str = "auto"  # as SAC's: auto augments s' of the target except under SVEA; augmented | clean
    svea_alpha: float = 0.5
    svea_beta: float = 0.5
    svea_augment: str = "conv"
    aux_weight: float = 1.0  # weight of the objective's loss (CURL, DeepMDP) added to the TD loss
    grad_clip: float = 10.0  # 0: off
    oscillation_window: int = 0  # > 0: the AIC study's oscillation indicator of the encoder's last conv over T updates

    def __post_init__(self):
        check_sizes(self, "agent", ("batch_size", "hidden_dim", "hidden_depth"))
        check_sizes(self, "agent", ("oscillation_window",), minimum=0)
        if self.k_target < 1 or self.m_q < 1 or self.target_update_every < 1:
            raise ConfigError("agent.k_target, agent.m_q and agent.target_update_every must be >= 1")
        if not 0.0 < self.target_tau <= 1.0:
            raise ConfigError(f"agent.target_tau={self.target_tau} must be in (0, 1]; 1 is a hard copy")
        for key in ("augment", "svea_augment"):
            if getattr(self, key) not in AGENT_AUGMENTS:
                raise ConfigError(f"agent.{key}={getattr(self, key)!r}; choose one of: {', '.join(AGENT_AUGMENTS)}")
        if self.svea and self.m_q > 1:
            raise ConfigError(f"agent.svea=true takes one view per stream (Eq. 10), got agent.m_q={self.m_q}; "
                              "set agent.m_q=1")
        check_target_augment(self)


def epsilon_at(cfg: DQNConfig, step: int) -> float:
    """Linear decay from eps_init to eps_final over eps_steps agent steps, then constant."""
    mix = float(np.clip(step / max(cfg.eps_steps, 1), 0.0, 1.0))
    return (1.0 - mix) * cfg.eps_init + mix * cfg.eps_final


def explore(eps: float, num_actions: int) -> np.ndarray | None:
    """With probability ``eps`` a uniform random action (int64 scalar), else None (act greedily). ``eps`` 0
    draws nothing: a greedy evaluation leaves every RNG where it was. Shared by DQN and AIC on DQN."""
    if eps > 0 and torch.rand(()).item() < eps:
        return np.asarray(torch.randint(num_actions, ()).item(), dtype=np.int64)
    return None


def dqn_target(reward: Tensor, discount: Tensor, next_q_target: Tensor, next_q_online: Tensor | None = None) -> Tensor:
    """r + discount * Q_target(s', a*): a* = argmax Q_target (DQN) or argmax Q_online (double Q).

    reward, discount: (B, 1), discount = gamma**n (1 - terminated) for n-step returns; next_q_*: (B, A).
    Returns (B, 1).
    """
    chooser = next_q_target if next_q_online is None else next_q_online
    best = chooser.argmax(dim=1, keepdim=True)
    return td_target(reward, discount, next_q_target.gather(1, best))


class QHead(nn.Module):
    """Q(z, .) for every discrete action: an MLP on the encoder's features, (B, repr) -> (B, A)."""

    def __init__(self, repr_dim: int, num_actions: int, hidden_dim: int, hidden_depth: int):
        super().__init__()
        self.net = mlp(repr_dim, hidden_dim, num_actions, hidden_depth)

    def forward(self, z: Tensor) -> Tensor:
        return self.net(z)


class DQN:
    """Deep Q-learning on an encoder's features. See ``update`` for the order of operations."""

    def __init__(self, cfg: DQNConfig, encoder: nn.Module, obs_shape: tuple, action_space,
                 device: torch.device, objective: nn.Module | None = None, precision: str = "fp32",
                 channels_last: bool = False):
        if not hasattr(action_space, "n"):
            raise ConfigError(f"agent.name=dqn needs Discrete actions, got {action_space}; use sac or drqv2")
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.num_actions = int(action_space.n)
        self.inputs = accel.InputPath(precision, channels_last, obs_shape)
        self.encoder = encoder.to(self.device)
        self.frozen = encoder_frozen(encoder)
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
        self.q = QHead(encoder.repr_dim, self.num_actions, cfg.hidden_dim, cfg.hidden_depth).to(self.device)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.objective = objective.to(self.device) if objective is not None else None
        self.inputs.place(self.encoder, self.encoder_target, self.objective)
        # every encoder parameter, frozen or not: Adam skips those without a gradient (as SAC / DrQ-v2)
        self.q_opt = adam(list(self.q.parameters()) + list(self.encoder.parameters()), lr=cfg.lr)
        self.objective_opt = self.objective.make_optimizer() if self.objective is not None else None
        self.aug = agent_augment(cfg.augment, cfg.augment_pad, self.inputs)
        self.svea_aug = agent_augment(cfg.svea_augment, cfg.augment_pad, self.inputs) if cfg.svea else None
        self.no_aug = agent_augment("none", 0, self.inputs)  # the target's s' where it is unaugmented
        self.updates = 0

    def set_encoder_trainable(self, trainable: bool) -> None:
        """Freeze or unfreeze the encoder between stages (``requires_grad``, mode, ``self.frozen``)."""
        set_trainable_(self.encoder, trainable)
        self.frozen = encoder_frozen(self.encoder)

    def _q_values(self, encoder: nn.Module, q: nn.Module, obs: Tensor, frozen: bool = False) -> tuple[Tensor, Tensor]:
        """(z, Q(z, .)) in one encoder pass; Q in fp32. ``frozen``: the encoder pass takes no gradient
        (the Q head still does)."""
        with autocast(self.device, self.precision):
            with torch.no_grad() if frozen else torch.enable_grad():
                z = encoder(self.inputs(obs))
            return z, q(z).float()

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        random_action = explore(self.cfg.eval_eps if eval_mode else epsilon_at(self.cfg, step), self.num_actions)
        if random_action is not None:
            return random_action
        obs_t = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        with evaluating(self.encoder, self.q):
            _, q = self._q_values(self.encoder, self.q, obs_t)
        return np.asarray(q.argmax(dim=1)[0].item(), dtype=np.int64)

    def update(self, batch: Batch, step: int) -> dict[str, float]:
        """Target under no_grad (K views), Q on M views (or SVEA's two streams) + objective, step, target."""
        batch = batch.to(self.device)
        target_q = self._target_q(batch)
        obs, weights = critic_views(batch.obs, self.aug, self.cfg.m_q, self.svea_aug,
                               (self.cfg.svea_alpha, self.cfg.svea_beta))
        z, q_all = self._q_values(self.encoder, self.q, obs, frozen=self.frozen)
        action = batch.action.long().view(-1, 1).repeat(len(weights), 1)
        q = q_all.gather(1, action)
        per_row = F.huber_loss(q, target_q.repeat(len(weights), 1), delta=self.cfg.huber_delta, reduction="none")
        w = torch.tensor(weights, device=self.device).repeat_interleave(len(batch)).unsqueeze(1)
        td_loss = (w * per_row).sum() / len(batch)
        loss, metrics = td_loss, {}
        if self.objective is not None:
            with autocast(self.device, self.precision):
                aux_loss, metrics = self.objective.loss(self.encoder, self._objective_batch(batch), z=z[:len(batch)])
            loss = loss + self.cfg.aux_weight * aux_loss
        metrics.update(self._step(loss))
        self.updates += 1
        if self.updates % self.cfg.target_update_every == 0:
            soft_update_(self.q_target, self.q, self.cfg.target_tau)
            soft_update_(self.encoder_target, self.encoder, self.cfg.target_tau)
        metrics.update({"critic/loss": td_loss.item(), "critic/q": q[:len(batch)].mean().item(),
                        "critic/target_q": target_q.mean().item(), "explore/epsilon": epsilon_at(self.cfg, step)})
        return metrics

    @torch.no_grad()
    def _target_q(self, batch: Batch) -> Tensor:
        """dqn_target averaged over K augmentations of next_obs; target (and double-Q online) passes in
        eval mode (BatchNorm on running statistics)."""
        k, size = self.cfg.k_target, len(batch)
        aug = self.aug if augments_target(self.cfg) else self.no_aug  # SVEA: the unaugmented s'
        next_obs = self.inputs.shared(aug(repeat(batch.next_obs, k)))
        with evaluating(self.encoder, self.encoder_target):
            _, next_q_target = self._q_values(self.encoder_target, self.q_target, next_obs)
            next_q_online = self._q_values(self.encoder, self.q, next_obs)[1] if self.cfg.double_q else None
        target = dqn_target(repeat(batch.reward, k), repeat(batch.discount, k), next_q_target, next_q_online)
        return target.view(k, size, 1).mean(0)

    def _objective_batch(self, batch: Batch) -> Batch:
        """The batch objectives read: the one-step view (``Batch.transition``: a dynamics head sees r_t and
        o_{t+1}, not the n-step return), discrete actions as one-hot float rows (B, A), as Box actions."""
        batch = batch.transition()
        return replace(batch, action=F.one_hot(batch.action.long().view(-1), self.num_actions).float())

    def _step(self, loss: Tensor) -> dict[str, float]:
        """Backward and step (each optimizer clipped on its own); returns the gradient taps' metrics
        (the oscillation indicator reads the encoder's TD gradient before clipping)."""
        taps = guarded_step([self.q_opt, self.objective_opt], loss, "critic/loss", "a DQN update",
                            self.cfg.grad_clip, clip="each")
        if self.objective is not None:
            self.objective.after_update(self.encoder)
        return taps

    # ------------------------------------------------------------------ persistence
    def parts(self) -> dict[str, nn.Module]:
        parts = {"encoder": self.encoder, "critic": self.q}
        if self.objective is not None:
            parts["objective"] = self.objective
        return parts

    def target_networks(self) -> dict[str, list[tuple[nn.Module, nn.Module]]]:
        """part -> [(target network, the module it tracks)]: a loaded part is copied into its targets."""
        return {"encoder": [(self.encoder_target, self.encoder)], "critic": [(self.q_target, self.q)]}

    def state_dict(self) -> dict:
        state = {key: getattr(self, key).state_dict() for key in ("encoder", "encoder_target", "q", "q_target",
                                                                   "q_opt")}
        state["updates"] = torch.tensor(self.updates)
        state.update(objective_state(self.objective, self.objective_opt))
        return state

    def load_state_dict(self, state: dict) -> None:
        for key in ("encoder", "encoder_target", "q", "q_target", "q_opt"):
            getattr(self, key).load_state_dict(state[key])
        self.updates = int(state["updates"])
        load_objective_state(self.objective, self.objective_opt, state)


def make_dqn(cfg: DQNConfig, encoder: nn.Module, obs_shape: tuple, action_space, device,
             objective: nn.Module | None = None, precision: str = "fp32", channels_last: bool = False) -> DQN:
    return DQN(cfg, encoder, obs_shape, action_space, device, objective, precision, channels_last)
