"""SAC from pixels or states, with DrQ, RAD, SVEA and auxiliary objectives by composition.

Docs: docs/methods/sac.md. Haarnoja et al. 2018 (SAC); Yarats et al. 2019 (SAC-AE: encoder trained by the
critic, actor on detached features, encoder target EMA); Kostrikov et al. 2020 (DrQ: random shift, target
averaged over K and Q loss over M augmentations); Hansen et al. 2021 (SVEA, task-adaptation study Eq. 10).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from visrep import accel
from visrep.agents.augmentation import (  # noqa: F401 - AGENT_AUGMENTS, agent_augment re-exported (presets, tests)
    AGENT_AUGMENTS,
    agent_augment,
    augments_target,
    check_target_augment,
    critic_views,
    repeat,
    svea_stream_metrics,
)
from visrep.agents.diagnostics import batch_diagnostics, feature_probe, grad_norm  # noqa: F401 - re-exported
from visrep.agents.networks import SquashedGaussianActor, TwinQ, adam, evaluating
from visrep.agents.targets import soft_update_, td_target
from visrep.encoders.pretrained import encoder_frozen, set_trainable_
from visrep.errors import ConfigError, check_finite, check_sizes
from visrep.objectives.step import load_objective_state, objective_state, objective_step
from visrep.step import clip_gradients, guarded_step, trainable_params
from visrep.taps import read_taps
from visrep.types import Batch
from visrep.utils import autocast


@dataclass(frozen=True)
class SACConfig:
    """Defaults: the task-adaptation study's appendix table (pixel SAC / SAC+AE)."""
    # where update() reports its batch-mean Q and critic loss: the divergence guard reads them (train/divergence.py)
    value_keys: ClassVar[tuple[str, str]] = ("critic/q", "critic/loss")

    name: str = "sac"
    batch_size: int = 128
    hidden_dim: int = 1024
    hidden_depth: int = 2
    critic_lr: float = 1e-3
    actor_lr: float = 1e-3
    alpha_lr: float = 1e-4
    alpha_beta1: float = 0.5
    init_temperature: float = 0.1
    target_entropy: float | None = None  # None: -|A|
    critic_tau: float = 0.01
    encoder_tau: float = 0.05
    critic_target_update_every: int = 2
    actor_update_every: int = 2
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    actor_head: str = "own"  # own: the actor projects detached trunk features itself (SAC-AE); shared
    augment: str = "none"  # none | shift (DrQ) | crop | resized_crop | translate (RAD) | conv | overlay
    augment_pad: int = 4
    k_target: int = 1  # DrQ K: target Q averaged over K augmentations of next_obs
    m_q: int = 1  # DrQ M: critic loss averaged over M augmentations of obs
    svea: bool = False  # SVEA: Q on [s, tau(s)] against unaugmented-next targets (Eq. 10)
    # auto: next_obs of the target gets agent.augment (DrQ, RAD) except under SVEA, whose targets come from
    # the unaugmented s' (the study's Eq. 10, Alg. 1); augmented | clean force it (SVEA's code: augmented)
    target_augment: str = "auto"
    svea_alpha: float = 0.5
    svea_beta: float = 0.5
    svea_augment: str = "conv"
    aux_weight: float = 1.0  # weight of the objective's loss added to the critic loss
    grad_clip: float = 0.0  # 0: off
    micro_batch: int = 0  # > 0: critic forward/backward in chunks of this many rows (accel.row_chunks; same math)
    oscillation_window: int = 0  # > 0: log the AIC study's oscillation indicator of the last conv over T updates
    diagnostics: bool = False  # log diagnostics/* (gradient norms before clipping, |z|, max |r|, discounts; issue 12)
    # the state-SAC fast update (identity encoder only; accel/mlp_update.py, docs/methods/sac.md):
    update_path: str = "modules"  # modules | functional (same math, eager, fewer ops) | compiled (torch.compile)
    mlp_precision: str = "fp32"  # fp32 | bf16 | auto (bf16 where probed fast): wide MLP layers, non-modules paths

    def __post_init__(self):
        check_sizes(self, "agent", ("batch_size", "hidden_dim", "hidden_depth", "critic_target_update_every",
                                    "actor_update_every"))
        check_sizes(self, "agent", ("augment_pad", "micro_batch", "oscillation_window"), minimum=0)
        if self.actor_head not in ("own", "shared"):
            raise ValueError(f"agent.actor_head={self.actor_head!r}; choose own or shared")
        if self.k_target < 1 or self.m_q < 1:
            raise ValueError("agent.k_target and agent.m_q must be >= 1")
        for key in ("augment", "svea_augment"):
            if getattr(self, key) not in AGENT_AUGMENTS:
                raise ValueError(f"agent.{key}={getattr(self, key)!r}; choose one of: {', '.join(AGENT_AUGMENTS)}")
        from visrep.accel.mlp_update import MLP_PRECISIONS, UPDATE_PATHS

        if self.update_path not in UPDATE_PATHS:
            raise ConfigError(f"agent.update_path={self.update_path!r}; choose one of: {', '.join(UPDATE_PATHS)}")
        if self.mlp_precision not in MLP_PRECISIONS:
            raise ConfigError(f"agent.mlp_precision={self.mlp_precision!r}; choose one of: {', '.join(MLP_PRECISIONS)}")
        if self.mlp_precision != "fp32" and self.update_path == "modules":
            raise ConfigError(f"agent.mlp_precision={self.mlp_precision} applies to the functional update only; set "
                              "agent.update_path=functional or compiled (or precision=bf16 for the modules path)")
        if self.svea and self.m_q > 1:  # Eq. 10 has one view per stream; extra views would be dropped
            raise ConfigError(f"agent.svea=true takes one view per stream (Eq. 10), got agent.m_q={self.m_q}; "
                              "set agent.m_q=1")
        check_target_augment(self)


optimizer_params = trainable_params  # the one definition lives in visrep/step.py


class CriticPasses:
    """What the critic's forward passes leave for its step and metrics: the loss (summed over row
    chunks), the first view's trunk features, Q1 per row, and on request the per-row squared TD errors
    (SVEA's stream metrics) and the projected features (diagnostics); the last chunk's loss and
    features (the joint step's, which runs one chunk)."""

    def __init__(self, size: int):
        self.size, self.loss_value = size, 0.0
        self.hs: list[Tensor] = []
        self.qs: list[Tensor] = []
        self.squared: list[Tensor] = []
        self.zs: list[Tensor] = []
        self.last_loss: Tensor | None = None
        self.last_z: Tensor | None = None

    def add(self, loss: Tensor, h: Tensor, z: Tensor, q1: Tensor, squared: Tensor, keep_squared: bool,
            keep_z: bool) -> None:
        self.loss_value += loss.item()
        self.hs.append(h.detach())
        self.qs.append(q1.detach())
        if keep_squared:
            self.squared.append(squared.detach())
        if keep_z:
            self.zs.append(z.detach())
        self.last_loss, self.last_z = loss, z

    @property
    def h(self) -> Tensor:
        """The first view's trunk features (one chunk: no copy)."""
        return (self.hs[0] if len(self.hs) == 1 else torch.cat(self.hs))[:self.size]

    @property
    def z_obs(self) -> Tensor:
        return torch.cat(self.zs)[:self.size]


class SAC:
    """Soft actor-critic with a critic-trained encoder. See ``update`` for the order of operations."""

    def __init__(self, cfg: SACConfig, encoder: nn.Module, obs_shape: tuple, action_space,
                 device: torch.device, objective: nn.Module | None = None, precision: str = "fp32",
                 channels_last: bool = False):
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.action_dim = int(np.prod(action_space.shape))
        self.inputs = accel.InputPath(precision, channels_last, obs_shape)
        self.encoder = encoder.to(self.device)
        self.frozen = encoder_frozen(encoder)
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
        self.critic = TwinQ(encoder.repr_dim, self.action_dim, cfg.hidden_dim, cfg.hidden_depth).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        actor_head = encoder.new_head() if cfg.actor_head == "own" else nn.Identity()
        self.actor = SquashedGaussianActor(actor_head, encoder.repr_dim, self.action_dim, cfg.hidden_dim,
                                           cfg.hidden_depth, cfg.log_std_min, cfg.log_std_max).to(self.device)
        self.log_alpha = torch.tensor(float(np.log(cfg.init_temperature)), device=self.device, requires_grad=True)
        self.target_entropy = -float(self.action_dim) if cfg.target_entropy is None else cfg.target_entropy
        self.objective = objective.to(self.device) if objective is not None else None
        self.inputs.place(self.encoder, self.encoder_target, self.objective)
        # every encoder parameter, frozen or not: Adam skips those without a gradient and keeps their
        # state, so set_encoder_trainable(True) resumes stepping them where they stopped
        self.critic_opt = adam(list(self.critic.parameters()) + list(self.encoder.parameters()), lr=cfg.critic_lr)
        self.actor_opt = adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.alpha_opt = adam([self.log_alpha], lr=cfg.alpha_lr, betas=(cfg.alpha_beta1, 0.999))
        self.objective_opt = self.objective.make_optimizer() if self.objective is not None else None
        self.aug = agent_augment(cfg.augment, cfg.augment_pad, self.inputs)
        self.svea_aug = agent_augment(cfg.svea_augment, cfg.augment_pad, self.inputs)
        self.no_aug = agent_augment("none", 0, self.inputs)  # the target's s' where it is unaugmented
        self.fast = self._fast_update() if cfg.update_path != "modules" else None
        self.updates = 0  # updates so far: the actor / target cadence counts these

    def _fast_update(self):
        """The functional / compiled update of ``accel.mlp_update``: MLPs on states only."""
        from visrep.accel.mlp_update import MLPUpdate

        cfg = self.cfg
        blockers = [what for what, bad in (
            ("an encoder with parameters (it needs encoder.name=identity)",
             any(True for _ in self.encoder.parameters())),
            ("pixel observations", getattr(self.encoder, "pixels", False)),
            ("an objective", self.objective is not None), ("agent.augment", cfg.augment != "none"),
            ("agent.k_target / m_q > 1", cfg.k_target > 1 or cfg.m_q > 1), ("agent.svea", cfg.svea),
            ("agent.actor_head=shared", cfg.actor_head != "own"), ("agent.micro_batch", cfg.micro_batch > 0),
            ("agent.diagnostics", cfg.diagnostics),
            ("precision=bf16 (use agent.mlp_precision)", self.precision != "fp32")) if bad]
        if blockers:  # the whole fix at once: the modules path takes no agent.mlp_precision (SACConfig)
            fix = "agent.update_path=modules" + (" agent.mlp_precision=fp32" if cfg.mlp_precision != "fp32" else "")
            raise ConfigError(f"agent.update_path={cfg.update_path} is SAC on states through MLPs only; this run has "
                              f"{', '.join(blockers)}: set {fix}")
        return MLPUpdate(self, cfg.update_path, cfg.mlp_precision)

    @property
    def alpha(self) -> Tensor:
        return self.log_alpha.exp()

    def set_encoder_trainable(self, trainable: bool) -> None:
        """Freeze or unfreeze the encoder between stages: ``requires_grad``, train / eval mode and
        ``self.frozen`` follow. The critic optimizer holds every encoder parameter: a frozen one gets
        no gradient, so Adam skips it and keeps its moments for when it is unfrozen. The encoder
        target's EMA keeps running while frozen: it tracks the fixed weights (docs/methods/sac.md)."""
        set_trainable_(self.encoder, trainable)
        self.frozen = encoder_frozen(self.encoder)

    def _trunk(self, encoder: nn.Module, obs: Tensor) -> Tensor:
        """Trunk features h, in the form the encoder's heads read."""
        with autocast(self.device, self.precision):
            return encoder.encode_trunk(self.inputs(obs))

    def _features(self, encoder: nn.Module, obs: Tensor) -> tuple[Tensor, Tensor]:
        """(trunk features h, projected features z) in one encoder pass."""
        h = self._trunk(encoder, obs)
        with autocast(self.device, self.precision):
            return h, encoder.head(h).float()

    def _actor_input(self, h: Tensor) -> Tensor:
        """The actor sees trunk features through its own head, or the critic's projection, detached."""
        if self.cfg.actor_head == "own":
            return h
        with autocast(self.device, self.precision):
            return self.encoder.head(h).float().detach()

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        obs_t = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        if self.fast is not None:  # the same policy (and random draw) without the module machinery
            noise = None if eval_mode else torch.randn(1, self.action_dim, device=self.device)
            return self.fast.act(obs_t, noise)[0].cpu().numpy()
        with evaluating(self.encoder, self.actor), autocast(self.device, self.precision):
            h = self._actor_input(self._trunk(self.encoder, obs_t))
            if eval_mode:  # the policy mean, drawing no random numbers
                action = torch.tanh(self.actor(h)[0])
            else:
                action = self.actor.sample(h)[0]
        return action[0].float().cpu().numpy()

    def update(self, batch: Batch, step: int) -> dict[str, float]:
        """One SAC update (Haarnoja et al. 2018, Alg. 1), its views as DrQ / RAD / SVEA configure them:
        the TD target, the critic (+ objective) step that trains the encoder, the actor and temperature
        on detached features, the targets' EMA."""
        batch = batch.to(self.device)
        if self.fast is not None:
            return self.fast.update(self, batch)  # the same algorithm in accel/mlp_update.py
        actor_due, target_due = self._cadence()
        target_q = self._target_q(batch)  # y = r + discount (min Q'(s', a') - alpha log pi(a'|s')), a' ~ pi
        metrics, h = self._update_critic(batch, target_q)  # J_Q over the critic's views
        if actor_due:
            metrics.update(self._update_actor_and_alpha(h.detach()))  # J_pi, J(alpha): no gradient to the encoder
        if target_due:
            soft_update_(self.critic_target, self.critic, self.cfg.critic_tau)
            soft_update_(self.encoder_target, self.encoder, self.cfg.encoder_tau)
        return metrics

    def _cadence(self) -> tuple[bool, bool]:
        """(actor due, target due) for this update, counted in updates (0, 1, ...), not env steps: with
        ``updates_per_step`` > 1 or ``update_every_steps`` > 1 an env-step count would clump or skip them."""
        index, self.updates = self.updates, self.updates + 1
        return index % self.cfg.actor_update_every == 0, index % self.cfg.critic_target_update_every == 0

    @torch.no_grad()
    def _target_q(self, batch: Batch) -> Tensor:
        """r + discount * (min target Q - alpha log pi), averaged over K augmented next observations (or of
        the unaugmented s': ``augments_target``). Both encoder passes run in eval mode (BatchNorm: running
        statistics, left unchanged)."""
        k, size = self.cfg.k_target, len(batch)
        aug = self.aug if augments_target(self.cfg) else self.no_aug
        next_obs = self.inputs.shared(aug(repeat(batch.next_obs, k)))  # two encoders read it
        with evaluating(self.encoder, self.encoder_target):
            with autocast(self.device, self.precision):
                next_trunk = self._trunk(self.encoder, next_obs)
                next_action, next_log_prob, _ = self.actor.sample(self._actor_input(next_trunk))
            _, next_z = self._features(self.encoder_target, next_obs)
        if self.cfg.diagnostics:  # the online view of s' and a' ~ pi(s'), for feature_probe (first K view)
            self._next_probe = (next_trunk[:size], next_action[:size])
        tq1, tq2 = self._q_net(self.critic_target, next_z, next_action)
        next_v = (torch.min(tq1, tq2) - self.alpha.detach() * next_log_prob).view(k, size, 1).mean(0)
        return td_target(batch.reward, batch.discount, next_v)

    def _critic_views(self, obs: Tensor) -> tuple[Tensor, list[float]]:
        """The observations the critic regresses, with their loss weights: DrQ's M augmented views
        (mean over M), or SVEA's two streams [aug(s), svea_aug(aug(s))] (Eq. 10, m_q == 1)."""
        return critic_views(obs, self.aug, self.cfg.m_q, self.svea_aug if self.cfg.svea else None,
                            (self.cfg.svea_alpha, self.cfg.svea_beta))

    def _update_critic(self, batch: Batch, target_q: Tensor | None = None) -> tuple[dict[str, float], Tensor]:
        """The critic loss J_Q = sum_v w_v * mean((Q1 - y)^2 + (Q2 - y)^2) over the critic's views (DrQ's M,
        SVEA's two streams) and its step, alone or joint with the objective; returns its metrics and the
        first view's trunk features (what the actor reads). ``target_q``: y (None: computed here first)."""
        if target_q is None:
            target_q = self._target_q(batch)
        obs, weights = self._critic_views(batch.obs)  # every view regresses on the same target
        optimizers = [self.critic_opt, self.objective_opt]
        _zero_grad(optimizers)
        # the critic's own step backs each row chunk as it goes (micro_batch); a joint one waits for the objective
        passes = self._critic_passes(obs, weights, batch.action, target_q, backward=self.objective is None)
        metrics = self._feature_probe(passes.z_obs, batch.action) if self.cfg.diagnostics else {}  # before the step
        if self.objective is None:
            metrics.update(read_taps(optimizers))  # gradient taps: the critic's encoder gradient, before clipping
            metrics.update(self._critic_grad_norms())
            self._clip_and_step(optimizers)
        else:
            metrics |= self._joint_step(batch, passes, optimizers)  # the feature probe's columns kept
        return metrics | self._critic_metrics(batch, passes, target_q), passes.h

    def _critic_passes(self, obs: Tensor, weights: list[float], action: Tensor, target_q: Tensor,
                       backward: bool) -> CriticPasses:
        """J_Q's forward over the views in row chunks of ``micro_batch`` (one chunk with an objective: its
        negatives are the whole batch), each chunk's loss backed at once when ``backward``; the chunks'
        gradients add up to the whole batch's."""
        size = len(target_q)
        action, target = action.repeat(len(weights), 1), target_q.repeat(len(weights), 1)
        w = torch.tensor(weights, device=self.device).repeat_interleave(size).unsqueeze(1)
        out = CriticPasses(size)
        for rows in accel.row_chunks(len(obs), self.cfg.micro_batch if self.objective is None else 0):
            with torch.no_grad() if self.frozen else torch.enable_grad():
                h, z = self._features(self.encoder, obs[rows])
            q1, q2 = self._q_net(self.critic, z, action[rows])
            squared = (q1 - target[rows]) ** 2 + (q2 - target[rows]) ** 2
            loss = (w[rows] * squared).sum() / size
            out.add(loss, h, z, q1, squared, keep_squared=self.cfg.svea, keep_z=self.cfg.diagnostics)
            if backward:
                _backward(loss, "critic/loss")
        return out

    def _joint_step(self, batch: Batch, passes: CriticPasses, optimizers: list) -> dict[str, float]:
        """Critic loss + aux_weight * objective loss, one backward (the pretrain step's shape). The
        objective reads the one-step view: a dynamics head (DeepMDP, DBC, sac_aux) sees r_t and o_{t+1}
        whatever n is."""
        check_finite(passes.loss_value, "critic/loss", "a SAC update")
        diagnostics: dict[str, float] = {}
        metrics = objective_step(self.objective, self.encoder, batch.transition(), optimizers,
                                 z=passes.last_z[:len(batch)], extra_loss=passes.last_loss, weight=self.cfg.aux_weight,
                                 grad_clip=self.cfg.grad_clip, clip_per_optimizer=True, precision=self.precision,
                                 name="critic/total_loss", where="a SAC update",
                                 before_step=lambda: diagnostics.update(self._critic_grad_norms()))
        return metrics | diagnostics

    def _critic_metrics(self, batch: Batch, passes: CriticPasses, target_q: Tensor) -> dict[str, float]:
        size = len(batch)
        metrics = {"critic/loss": passes.loss_value, "critic/q": torch.cat(passes.qs)[:size].mean().item(),
                   "critic/target_q": target_q.mean().item()}
        if self.cfg.svea:
            metrics.update(svea_stream_metrics(torch.cat(passes.qs), torch.cat(passes.squared), size))
        if self.cfg.diagnostics:
            metrics.update(batch_diagnostics(batch, target_q, passes.z_obs.norm(dim=-1)))
        return metrics

    @torch.no_grad()
    def _feature_probe(self, z: Tensor, action: Tensor) -> dict[str, float]:
        """``feature_probe`` of the online critic's Q1 at (s, a) of the critic's first view against
        (s', a' ~ pi(s')) of the target's first view, both through the online encoder."""
        next_trunk, next_action = self._next_probe
        with autocast(self.device, self.precision):
            next_z = self.encoder.head(next_trunk).float()
        return feature_probe(self.critic.q1, z, action, next_z, next_action, self.device, self.precision)

    def _q_net(self, critic: nn.Module, z: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        with autocast(self.device, self.precision):
            q1, q2 = critic(z, action)
        return q1.float(), q2.float()

    def _update_actor_and_alpha(self, h: Tensor) -> dict[str, float]:
        with torch.no_grad(), autocast(self.device, self.precision):
            z = self.encoder.head(h).float()  # the critic's view of the state, no gradient to it
        with autocast(self.device, self.precision):
            action, log_prob, _ = self.actor.sample(self._actor_input(h))
        q1, q2 = self._q_net(self.critic, z, action)
        actor_loss = (self.alpha.detach() * log_prob - torch.min(q1, q2)).mean()
        actor_grad_norm = self._step([self.actor_opt], actor_loss, "actor/loss")
        alpha_loss = (self.alpha * (-log_prob.detach() - self.target_entropy)).mean()
        self._step([self.alpha_opt], alpha_loss, "alpha/loss")
        metrics = {"actor/loss": actor_loss.item(), "actor/entropy": -log_prob.mean().item(),
                   "alpha/value": self.alpha.item(), "alpha/loss": alpha_loss.item()}
        if self.cfg.diagnostics:
            metrics["diagnostics/actor_grad_norm"] = actor_grad_norm
        return metrics

    def _step(self, optimizers: list, loss: Tensor, name: str) -> float:
        """Gradients for these optimizers' parameters only: the actor loss runs through the critic,
        whose weight gradients it must not pay for (nor leave behind). Returns their gradient norm
        before clipping when ``diagnostics`` is on (NaN when off: not computed)."""
        norm = [float("nan")]

        def look() -> None:
            if self.cfg.diagnostics:
                norm[0] = grad_norm(trainable_params(optimizers))

        guarded_step(optimizers, loss, name, "a SAC update", self.cfg.grad_clip, before_step=look, clip="each")
        return norm[0]

    def _critic_grad_norms(self) -> dict[str, float]:
        """The critic step's gradient norms, before clipping, of the Q networks and of the encoder
        (critic loss plus any objective loss), when ``diagnostics`` is on."""
        if not self.cfg.diagnostics:
            return {}
        return {"diagnostics/critic_grad_norm": grad_norm(self.critic.parameters()),
                "diagnostics/encoder_grad_norm": grad_norm(self.encoder.parameters())}

    @torch.no_grad()
    def q_values(self, batch: Batch) -> Tensor:
        """Q1(f(s), a) of the batch's unaugmented observations, encoder in eval mode, drawing no random
        numbers (the off-policy loop compares it with the replay's Monte-Carlo returns). (B, 1) float32."""
        batch = batch.to(self.device)
        with evaluating(self.encoder, self.critic):
            _, z = self._features(self.encoder, batch.obs)
            q1, _ = self._q_net(self.critic, z, batch.action)
        return q1.cpu()

    def _clip_and_step(self, optimizers: list) -> None:
        """Clip (``grad_clip``, each optimizer on its own) and step: the micro-batched critic's end."""
        optimizers = [opt for opt in optimizers if opt is not None]
        if self.cfg.grad_clip > 0:
            clip_gradients(optimizers, self.cfg.grad_clip, "each")
        for opt in optimizers:
            opt.step()

    # ------------------------------------------------------------------ persistence
    def parts(self) -> dict[str, nn.Module]:
        parts = {"encoder": self.encoder, "actor": self.actor, "critic": self.critic}
        if self.objective is not None:
            parts["objective"] = self.objective
        return parts

    def target_networks(self) -> dict[str, list[tuple[nn.Module, nn.Module]]]:
        """part -> [(target network, the module it tracks)]: a loaded part is copied into its targets."""
        return {"encoder": [(self.encoder_target, self.encoder)], "critic": [(self.critic_target, self.critic)]}

    def transferable_tensors(self) -> dict[str, Tensor]:
        """Single tensors ``init_parts`` may name besides ``parts()`` (visrep.transfer)."""
        return {"log_alpha": self.log_alpha}

    def state_dict(self) -> dict:
        state = {
            "encoder": self.encoder.state_dict(), "encoder_target": self.encoder_target.state_dict(),
            "critic": self.critic.state_dict(), "critic_target": self.critic_target.state_dict(),
            "actor": self.actor.state_dict(), "log_alpha": self.log_alpha.detach().clone(),
            "critic_opt": self.critic_opt.state_dict(), "actor_opt": self.actor_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(), "updates": self.updates,
        }
        state.update(objective_state(self.objective, self.objective_opt))
        return state

    def load_state_dict(self, state: dict) -> None:
        for key in ("encoder", "encoder_target", "critic", "critic_target", "actor"):
            getattr(self, key).load_state_dict(state[key])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        for key in ("critic_opt", "actor_opt", "alpha_opt"):
            getattr(self, key).load_state_dict(state[key])
        self.updates = int(state.get("updates", 0))  # checkpoints before the counter: restart the cadence
        load_objective_state(self.objective, self.objective_opt, state)


def make_sac(cfg: SACConfig, encoder: nn.Module, obs_shape: tuple, action_space, device,
             objective: nn.Module | None = None, precision: str = "fp32", channels_last: bool = False) -> SAC:
    return SAC(cfg, encoder, obs_shape, action_space, device, objective, precision, channels_last)


def _zero_grad(optimizers: list) -> None:
    for opt in optimizers:
        if opt is not None:
            opt.zero_grad(set_to_none=True)


def _backward(loss: Tensor, name: str, inputs: list[Tensor] | None = None) -> None:
    check_finite(loss.item(), name, "a SAC update")  # before backward: no non-finite gradient reaches a weight
    loss.backward(inputs=inputs)
