"""PPO with a clipped surrogate and Beta (Box) or categorical (Discrete) policies.

Docs: docs/methods/ppo.md. Schulman et al. 2017 (PPO, Eq. 7 clipped surrogate, Eq. 9 combined loss);
Chou et al. 2017 (Beta policies for bounded actions); decoupling study (appendix hyper-parameters,
TD(0) critic and one-step advantage, shared 6-conv encoder). With a frozen encoder the rollout
stores features and the update never runs the encoder (the study's memory and trainable-parameter
claims)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from gymnasium import spaces
from torch import Tensor, nn

from visrep.agents.ppo_parts import (  # noqa: F401  (beta_*, clipped_surrogate: this module's math API)
    BetaActor,
    CategoricalActor,
    Critic,
    beta_entropy,
    beta_log_prob,
    clipped_surrogate,
    evaluation_mode,
    normalized_advantage,
    ppo_loss,
)
from visrep.agents.targets import gae
from visrep.encoders.pretrained import encoder_frozen
from visrep.errors import check_sizes
from visrep.step import guarded_step
from visrep.types import Batch
from visrep.utils import autocast


@dataclass(frozen=True)
class PPOConfig:
    """Defaults: the decoupling study's appendix (buffer 5000, lr 1e-3, batch 128, 10 epochs
    ...)."""

    name: str = "ppo"
    rollout_steps: int = 5000  # agent steps per update (the study's "Buffer Size")
    epochs: int = 10
    batch_size: int = 128
    lr: float = 1e-3
    gamma: float = 0.99
    gae_lambda: float = 0.0  # 0: the study's one-step TD(0) advantage; 0.95: GAE
    clip: float = 0.1
    value_coef: float = 2.0
    entropy_coef: float = 1e-4
    hidden_dim: int = 100
    max_grad_norm: float = 0.5  # 0: off (the public baseline clips at 0.5)
    value_loss: Literal["smooth_l1", "mse"] = "smooth_l1"
    normalize_advantage: bool = False
    aux_weight: float = 1.0  # weight of an objective's loss added to the PPO loss (joint paradigm)
    oscillation_window: int = 0  # > 0: the AIC study's oscillation indicator (last conv, T minibatch steps)

    def __post_init__(self) -> None:
        check_sizes(self, "agent", ("rollout_steps", "epochs", "batch_size", "hidden_dim"))
        check_sizes(self, "agent", ("oscillation_window",), minimum=0)
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"agent.gae_lambda={self.gae_lambda} must be in [0, 1]")


# ---------------------------------------------------------------- agent
class PPOAgent:
    """Actor-critic on a shared encoder; see module docstring. ``stored_shape`` / ``stored_dtype``
    describe what the rollout keeps per step: frames, or features when the encoder is frozen."""

    def __init__(
        self,
        cfg: PPOConfig,
        encoder: nn.Module,
        obs_shape: tuple,
        action_space: spaces.Space,
        device: torch.device,
        objective: nn.Module | None = None,
        precision: str = "fp32",
        channels_last: bool = False,
    ):
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.discrete = isinstance(action_space, spaces.Discrete)
        self.channels_last = channels_last and len(obs_shape) == 3
        self.encoder = encoder.to(self.device)
        if self.channels_last:
            self.encoder = self.encoder.to(memory_format=torch.channels_last)
        self.frozen = encoder_frozen(encoder)
        repr_dim = int(encoder.repr_dim)
        if self.discrete:
            self.actor = CategoricalActor(repr_dim, int(action_space.n), cfg.hidden_dim).to(
                self.device
            )
        else:
            assert isinstance(action_space, spaces.Box), (
                f"PPO needs a Box or Discrete space, got {action_space}"
            )
            self.low = torch.as_tensor(action_space.low, dtype=torch.float32, device=self.device)
            self.span = torch.as_tensor(
                action_space.high - action_space.low, dtype=torch.float32, device=self.device
            )
            self.actor = BetaActor(repr_dim, int(np.prod(action_space.shape)), cfg.hidden_dim).to(
                self.device
            )
        self.critic = Critic(repr_dim, cfg.hidden_dim).to(self.device)
        self.objective = objective.to(self.device) if objective is not None else None
        self.stored_shape = (repr_dim,) if self.frozen else tuple(obs_shape)
        self.stored_dtype = np.float32 if self.frozen else np.dtype(encoder_dtype(obs_shape))
        self.action_shape = () if self.discrete else tuple(action_space.shape)
        self.action_dtype = np.int64 if self.discrete else np.float32
        params = [
            p
            for m in (self.encoder, self.actor, self.critic)
            for p in m.parameters()
            if p.requires_grad
        ]
        self.optimizer = torch.optim.Adam(params, lr=cfg.lr)
        self.objective_optimizer = (
            self.objective.make_optimizer() if self.objective is not None else None
        )

    # ------------------------------------------------------------ acting
    def _obs_tensor(self, obs: np.ndarray | Tensor) -> Tensor:
        x = torch.as_tensor(obs, device=self.device)
        if self.channels_last and x.ndim == 4:
            x = x.contiguous(memory_format=torch.channels_last)
        return x

    def features(self, stored: Tensor) -> Tensor:
        """Stored rollout items (frames, or features when frozen) -> z (B, repr_dim)."""
        if self.frozen:
            return stored.float()
        with autocast(self.device, self.precision):
            return self.encoder(self._obs_tensor(stored)).float()

    @torch.no_grad()
    def store(self, obs: np.ndarray) -> np.ndarray:
        """What the rollout keeps for ``obs`` (one observation): a copy, or its frozen features."""
        if not self.frozen:
            return np.asarray(obs)
        with evaluation_mode(self.encoder), autocast(self.device, self.precision):
            z = self.encoder(self._obs_tensor(obs[None]))
        return z.float()[0].cpu().numpy()

    def _value(self, z: Tensor) -> Tensor:
        with autocast(self.device, self.precision):
            return self.critic(z)  # float32 out

    def _policy(self, z: Tensor) -> Tensor | tuple[Tensor, Tensor]:
        """Logits (Discrete) or Beta (alpha, beta) (Box) at ``z``, in float32."""
        with autocast(self.device, self.precision):
            return self.actor(z)

    @torch.no_grad()
    def explore(self, stored: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Sample from the policy on one stored observation -> (env action, sample, log-prob)."""
        with evaluation_mode(self.encoder):  # one observation: BatchNorm uses its running statistics
            z = self.features(torch.as_tensor(stored[None], device=self.device))
        if self.discrete:
            dist = torch.distributions.Categorical(logits=self._policy(z))
            sample = dist.sample()
            return sample.cpu().numpy()[0], sample.cpu().numpy()[0], float(dist.log_prob(sample)[0])
        alpha, beta = self._policy(z)
        # keep samples off {0, 1}: float32 Beta sampling can round onto the boundary (log-prob -inf)
        x = torch.distributions.Beta(alpha, beta).sample().clamp(1e-6, 1.0 - 1e-6)
        log_prob = float(beta_log_prob(alpha, beta, x)[0])
        return self._to_env(x)[0], x.cpu().numpy()[0], log_prob

    def _to_env(self, x: Tensor) -> np.ndarray:
        return (self.low + self.span * x).cpu().numpy().astype(np.float32)

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        """Env action for one observation; eval_mode: Beta mean / argmax (no exploration noise)."""
        stored = self.store(obs)
        if not eval_mode:
            return self.explore(stored)[0]
        with evaluation_mode(self.encoder):
            z = self.features(torch.as_tensor(stored[None], device=self.device))
        if self.discrete:
            return self._policy(z).argmax(-1).cpu().numpy()[0]
        alpha, beta = self._policy(z)
        return self._to_env(alpha / (alpha + beta))[0]

    # ------------------------------------------------------------ learning
    @torch.no_grad()
    def values(self, stored: Tensor, chunk: int = 512) -> Tensor:
        """V of stored observations (N, ...) -> (N,), in chunks to bound activation memory.

        A target pass: the encoder runs in eval mode (running statistics, none updated)."""
        if not len(stored):
            return torch.zeros(0)
        with evaluation_mode(self.encoder):
            return torch.cat(
                [
                    self._value(self.features(stored[i : i + chunk].to(self.device)))
                    for i in range(0, len(stored), chunk)
                ]
            )

    def advantages(self, rollout: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """TD(0) (gae_lambda=0, the study) or GAE advantages and value targets, both (T,)."""
        values = self.values(rollout["obs"])
        next_values = torch.cat([values[1:], values.new_zeros(1)])
        if len(rollout["final_index"]):
            next_values[rollout["final_index"].to(self.device)] = self.values(rollout["final_obs"])
        return gae(
            rollout["reward"].to(self.device),
            values,
            next_values,
            rollout["terminated"].to(self.device),
            rollout["ends"].to(self.device),
            self.cfg.gamma,
            self.cfg.gae_lambda,
        )

    def update(self, rollout: dict[str, Tensor], step: int) -> dict[str, float]:
        """Epochs of shuffled minibatches over one rollout (``RolloutBuffer.tensors()``).

        Advantages come from eval-mode value passes; the minibatch steps run the encoder in train
        mode (a frozen encoder stays in eval mode)."""
        cfg = self.cfg
        advantage, target = self.advantages(rollout)
        if cfg.normalize_advantage:
            advantage = normalized_advantage(advantage)
        totals: dict[str, float] = {}
        oscillation: dict[str, float] = {}
        n_batches = 0
        was_training = self.encoder.training
        self.encoder.train(not self.frozen)
        try:
            for _ in range(cfg.epochs):
                for idx in torch.randperm(len(advantage)).split(cfg.batch_size):
                    metrics, indicator = self._minibatch(
                        rollout, idx, advantage[idx.to(self.device)], target[idx.to(self.device)]
                    )
                    # a step function of the minibatch steps: the last completed block's value, not a mean
                    oscillation |= indicator
                    for key, value in metrics.items():
                        totals[key] = totals.get(key, 0.0) + value
                    n_batches += 1
        finally:
            self.encoder.train(was_training)
        out = {k: v / n_batches for k, v in totals.items()} | oscillation
        out["ppo/value_target"] = float(target.mean())
        out["ppo/advantage"] = float(advantage.mean())
        return out

    @torch.no_grad()
    def policy_summary(self, z: Tensor) -> dict[str, float]:
        """Mean Beta alpha, beta and mean env action per action dimension at features ``z`` (B, D).

        What the evaluation (the Beta mean) does, logged with each update as the mean over its minibatches:
        on CarRacing the mean action starts at gas = brake = 0.5, where the car only creeps
        (docs/methods/ppo.md "The mean policy"). An actor pass on detached features: no encoder pass."""
        alpha, beta = self._policy(z.detach())
        mean_action = self.low + self.span * (alpha / (alpha + beta))
        out = {}
        for d in range(alpha.shape[1]):
            out[f"ppo/alpha_{d}"] = float(alpha[:, d].mean())
            out[f"ppo/beta_{d}"] = float(beta[:, d].mean())
            out[f"ppo/mean_action_{d}"] = float(mean_action[:, d].mean())
        return out

    def _minibatch(
        self, rollout: dict[str, Tensor], idx: Tensor, advantage: Tensor, target: Tensor
    ) -> tuple[dict[str, float], dict[str, float]]:
        """One minibatch step: its metrics, and the oscillation indicator's ({} until a block is complete)."""
        cfg = self.cfg
        stored = rollout["obs"][idx].to(self.device)
        action = rollout["action"][idx].to(self.device)
        z = self.features(stored)
        log_prob, entropy = self.log_prob_entropy(z, action)
        old_log_prob = rollout["log_prob"][idx].to(self.device)
        # Schulman et al. 2017, Eq. 9 (value loss and entropy bonus added to the surrogate)
        loss, terms = ppo_loss(log_prob, old_log_prob, advantage, self._value(z), target, entropy,
                               cfg.clip, cfg.value_coef, cfg.entropy_coef, cfg.value_loss)
        metrics = {}
        if self.objective is not None and not self.frozen:
            with autocast(self.device, self.precision):  # objectives return fp32 losses
                aux_loss, metrics = self.objective.loss(
                    self.encoder, self._aux_batch(rollout, idx, action), z=z
                )
            loss = loss + cfg.aux_weight * aux_loss
        # max_grad_norm clips the policy's parameters (SB3's rule), not an objective's heads; the
        # gradient taps (the oscillation indicator) read the gradient before clipping, as elsewhere
        oscillation = guarded_step([self.optimizer, self.objective_optimizer], loss, "ppo/loss", "a PPO update",
                                   cfg.max_grad_norm, clip=[self.optimizer])
        if self.objective_optimizer is not None:
            self.objective.after_update(self.encoder)
        return {
            **{f"ppo/{name}": term.item() for name, term in terms.items()},
            "ppo/loss": loss.item(),
            **metrics,
            **({} if self.discrete else self.policy_summary(z)),
        }, oscillation

    def log_prob_entropy(self, z: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        """Log-probability of stored ``action`` and the policy entropy at ``z``: both (B,)."""
        if self.discrete:
            dist = torch.distributions.Categorical(logits=self._policy(z))
            return dist.log_prob(action), dist.entropy()
        alpha, beta = self._policy(z)
        return beta_log_prob(alpha, beta, action), beta_entropy(alpha, beta)

    def _aux_batch(self, rollout: dict[str, Tensor], idx: Tensor, action: Tensor) -> Batch:
        # s_{t+1}: the next slot, or the kept final observation where the episode ended at t
        next_idx = (idx + 1).clamp(max=len(rollout["obs"]) - 1)
        next_obs = rollout["obs"][next_idx].clone()
        pos = {int(t): k for k, t in enumerate(rollout["final_index"])}
        for row, t in enumerate(idx.tolist()):
            if t in pos:
                next_obs[row] = rollout["final_obs"][pos[t]]
        reward = rollout["reward"][idx].unsqueeze(-1)
        discount = self.cfg.gamma * (1.0 - rollout["terminated"][idx].float()).unsqueeze(-1)
        return Batch(rollout["obs"][idx], action, reward, discount, next_obs).to(self.device)

    # ------------------------------------------------------------ state
    def parts(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "actor": self.actor, "critic": self.critic}

    def state_dict(self) -> dict:
        state = {name: m.state_dict() for name, m in self.parts().items()}
        state["optimizer"] = self.optimizer.state_dict()
        if self.objective is not None:
            state["objective"] = self.objective.state_dict()
            if self.objective_optimizer is not None:
                state["objective_optimizer"] = self.objective_optimizer.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        for name, module in self.parts().items():
            module.load_state_dict(state[name])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.objective is not None and "objective" in state:
            self.objective.load_state_dict(state["objective"])
            if self.objective_optimizer is not None and "objective_optimizer" in state:
                self.objective_optimizer.load_state_dict(state["objective_optimizer"])


def encoder_dtype(obs_shape: tuple) -> type:
    """uint8 for pixel observations (C, H, W), float32 for states (D,)."""
    return np.uint8 if len(obs_shape) == 3 else np.float32


def make_ppo(
    cfg: PPOConfig,
    encoder: nn.Module,
    obs_shape: tuple,
    action_space: spaces.Space,
    device: torch.device | str,
    objective: nn.Module | None = None,
    precision: str = "fp32",
    channels_last: bool = False,
) -> PPOAgent:
    """Build a PPO agent around ``encoder`` (frozen or trainable) for ``action_space`` (Box or
    Discrete)."""
    return PPOAgent(
        cfg,
        encoder,
        tuple(obs_shape),
        action_space,
        torch.device(device),
        objective,
        precision,
        channels_last,
    )
