"""AIC's representation half, one part held by AIC (SAC heads) and AIC-DQN (a Q head).

Docs: docs/methods/aic.md. The part owns the online encoder f^o, the momentum adaptor encoder f^m
(Eq. 1-2, ``encoders/adaptor.py``), the topology distillation W (Eq. 7-11) and the dynamics heads
R, P, G (Eq. 12-13), their one Adam (Eq. 14), and the representation step of Alg. 1 lines 7-11:

  8. theta^m <- EMA(theta^m, theta^o)            (``momentum_update="representation_step"``)
  9. a TD step on the adaptors beta by Eq. 4     (``representation_td``, the agent's own TD step on f^m)
 11. one step of L_encoder = w_t L_trans + w_r L_reward + w_s L_state + w_d L_dec on f^o, W, R, P, G

The dynamics heads read the batch's one-step view (``Batch.transition``: r_t and o_{t+1} even when the
TD step uses n-step returns). The teacher f^m(o_t) and P's target f^o(o_{t+1}) run BatchNorm in the
student's mode (``target_bn="batch"``: batch statistics, running statistics left untouched), so that
L_trans is exactly 0 at theta^m = theta^o, beta = 0, W = I.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import torch
from torch import Tensor, nn

from visrep import accel
from visrep.agents.networks import adam
from visrep.encoders.adaptor import MomentumAdaptorEncoder, momentum_source_weight
from visrep.encoders.pretrained import encoder_frozen, set_trainable_
from visrep.errors import ConfigError, check_sizes
from visrep.step import guarded_step
from visrep.types import Batch
from visrep.utils import autocast

MOMENTUM_UPDATES = ("representation_step", "stage")
POLICY_ENCODERS = ("online", "momentum")
TARGET_BN = ("batch", "running")
TERMS = ("reward", "state", "dec", "trans")

# the keys of this part that AICConfig and AICDQNConfig both carry (one set of rules: ``check_keys``)
KEYS = ("momentum_tau", "momentum_convention", "momentum_update", "representation_td", "policy_encoder",
        "encoder_lr", "trans_weight", "reward_weight", "state_weight", "dec_weight", "reward_scale", "distill_eps",
        "dynamics_hidden_dim", "dynamics_state", "target_bn", "grad_clip", "term_grad_every", "oscillation_window")


def check_keys(cfg) -> None:
    """Validate the representation keys of an AIC config (``KEYS``), one line per refusal."""
    check_sizes(cfg, "agent", ("dynamics_hidden_dim",))
    check_sizes(cfg, "agent", ("oscillation_window", "term_grad_every"), minimum=0)
    momentum_source_weight(cfg.momentum_tau, cfg.momentum_convention)  # validates both
    for key, choices in (("momentum_update", MOMENTUM_UPDATES), ("policy_encoder", POLICY_ENCODERS),
                         ("target_bn", TARGET_BN)):
        if getattr(cfg, key) not in choices:
            raise ConfigError(f"agent.{key}={getattr(cfg, key)!r} is not valid; choose one of: {', '.join(choices)}")
    for key in ("trans_weight", "reward_weight", "state_weight", "dec_weight", "grad_clip"):
        if getattr(cfg, key) < 0:
            raise ConfigError(f"agent.{key}={getattr(cfg, key)} must be >= 0 (0 drops the term / the clip)")
    if cfg.reward_scale <= 0:
        raise ConfigError(f"agent.reward_scale={cfg.reward_scale} must be > 0 (R regresses reward_scale * r_t)")


@contextlib.contextmanager
def batch_statistics(module: nn.Module) -> Iterator[None]:
    """Inside the block every BatchNorm of ``module`` normalises by the batch's statistics (train mode),
    and its running statistics come out exactly as they went in: the no-grad passes of a teacher or a
    target then see the features the student's train-mode pass sees, without moving any buffer."""
    norms = [m for m in module.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    saved = [(m, m.training, {k: b for k, b in m.named_buffers(recurse=False) if b is not None}) for m in norms]
    for m, _, buffers in saved:
        m.training = True
        for key, value in buffers.items():  # the pass moves copies; the originals (which a student's
            setattr(m, key, value.clone())  # graph may hold for its backward) are never written
    try:
        yield
    finally:
        for m, training, buffers in saved:
            m.training = training
            for key, value in buffers.items():
                setattr(m, key, value)


def grad_norms_on(z: Tensor, terms: dict[str, Tensor]) -> dict[str, float]:
    """||d term / d z|| per weighted loss term: how hard each term pulls f^o's output (its share of the
    encoder's gradient, which is J^T of these), without stepping anything."""
    norms = {}
    for name, term in terms.items():
        if not term.requires_grad:
            continue
        (grad,) = torch.autograd.grad(term, z, retain_graph=True, allow_unused=True)
        norms[f"grad_z/{name}"] = 0.0 if grad is None else grad.float().norm().item()
    return norms


class AICRepresentation:
    """f^o (``encoder``), f^m (``momentum``), W (``distillation``), R / P / G (``dynamics``), their Adam
    (``opt``) and the representation step (``update``). ``inputs`` is the pixel path both encoders read."""

    def __init__(self, cfg, encoder: nn.Module, obs_shape: tuple, device: torch.device, distillation: nn.Module,
                 dynamics: nn.Module, precision: str = "fp32", channels_last: bool = False):
        self.cfg, self.device, self.precision = cfg, torch.device(device), precision
        self.inputs = accel.InputPath(precision, channels_last, obs_shape)
        self.encoder = encoder.to(self.device)
        self.frozen = encoder_frozen(encoder)
        self.momentum = MomentumAdaptorEncoder(self.encoder).to(self.device)
        self.distillation, self.dynamics = distillation.to(self.device), dynamics.to(self.device)
        self.inputs.place(self.encoder, self.momentum)
        # every online parameter, frozen or not: Adam skips those without a gradient
        self.opt = adam(list(self.encoder.parameters()) + list(self.distillation.parameters())
                        + list(self.dynamics.parameters()), lr=cfg.encoder_lr)
        self.steps = 0  # representation steps so far: the term_grad_every cadence

    @property
    def policy_encoder(self) -> nn.Module:
        """What the policy acts on and the policy stage trains on: f^o, frozen there (Sec. 3.4: "the
        policy is learned continuously by freezing the encoder and conditioned on its output state"), or
        f^m (``policy_encoder="momentum"``, the adaptor encoder the TD losses tune)."""
        return self.encoder if self.cfg.policy_encoder == "online" else self.momentum

    def encode(self, encoder: nn.Module, obs: Tensor) -> Tensor:
        with autocast(self.device, self.precision):
            return encoder(self.inputs(obs)).float()

    def set_encoder_trainable(self, trainable: bool) -> None:
        """Freeze (policy stage) or unfreeze (representation stage) the online encoder f^o."""
        set_trainable_(self.encoder, trainable)
        self.frozen = encoder_frozen(self.encoder)

    def update_momentum(self) -> float:
        return self.momentum.update_momentum(self.encoder, self.cfg.momentum_tau, self.cfg.momentum_convention)

    def sync_momentum(self) -> bool:
        """Eq. 2 at a stage boundary when ``momentum_update="stage"`` (True); with
        ``"representation_step"`` the EMA ran in every representation step and this does nothing."""
        if self.cfg.momentum_update != "stage":
            return False
        self.update_momentum()
        return True

    def _target_mode(self, module: nn.Module):
        return batch_statistics(module) if self.cfg.target_bn == "batch" else _eval_mode(module)

    def update(self, batch: Batch, step: int, td_step: Callable[[Batch, int, nn.Module], dict]) -> dict[str, float]:
        """Alg. 1 lines 8-11 on one batch (on the device); ``td_step(batch, step, encoder)`` is the
        agent's TD step, called here on f^m (line 9)."""
        if self.frozen:
            raise RuntimeError("AIC representation_update with the online encoder frozen; call "
                               "agent.set_encoder_trainable(True) before a representation stage")
        cfg, metrics = self.cfg, {}
        if cfg.momentum_update == "representation_step":
            metrics["momentum/source_weight"] = self.update_momentum()
        if cfg.representation_td:
            metrics.update(td_step(batch, step, self.momentum))
        one = batch.transition()  # r_t and o_{t+1}: the heads are conditioned on a_t alone
        obs = self.inputs.shared(batch.obs)  # read by f^o and by the teacher f^m
        z = self.encode(self.encoder, obs)
        with torch.no_grad(), self._target_mode(self.encoder):
            next_z = self.encode(self.encoder, one.next_obs)  # P's target s^o_{t+1}: stop-gradient
        with autocast(self.device, self.precision):  # the heads return fp32 terms
            terms = self.dynamics.terms(z, one.action, one.reward * cfg.reward_scale, next_z, one.next_obs)
        weighted = {"reward": cfg.reward_weight * terms["reward"], "dec": cfg.dec_weight * terms["dec"]}
        if cfg.dynamics_state:
            weighted["state"] = cfg.state_weight * terms["state"]
        dynamics_loss = sum(weighted.values())
        metrics.update({f"dynamics/{k}": v.item() for k, v in terms.items()})
        metrics["dynamics/loss"] = dynamics_loss.item()
        if cfg.trans_weight > 0:
            with torch.no_grad(), self._target_mode(self.momentum):
                z_teacher = self.encode(self.momentum, obs)
            with autocast(self.device, self.precision):
                trans_loss, trans_metrics = self.distillation.loss(z, z_teacher)
            weighted["trans"] = cfg.trans_weight * trans_loss
            metrics.update(trans_metrics)
            metrics["representation/trans"] = trans_loss.item()
        loss = sum(weighted.values())
        if cfg.term_grad_every and self.steps % cfg.term_grad_every == 0:
            metrics.update(grad_norms_on(z, weighted))
        self.steps += 1
        # f^o is the encoder this loss trains (the TD loss moves only the adaptors): a gradient tap (the
        # oscillation indicator) reads its gradient here, before clipping
        metrics.update(guarded_step([self.opt], loss, "representation/loss", "an AIC representation update",
                                    cfg.grad_clip))
        metrics["representation/loss"] = loss.item()
        return metrics

    # ------------------------------------------------------------------ persistence (the agents' keys)
    MODULES = ("encoder", "momentum", "distillation", "dynamics")

    def state_dict(self) -> dict:
        state = {key: getattr(self, key).state_dict() for key in self.MODULES}
        state["representation_opt"] = self.opt.state_dict()
        state["representation_steps"] = self.steps
        return state

    def load_state_dict(self, state: dict) -> None:
        for key in self.MODULES:
            getattr(self, key).load_state_dict(state[key])
        self.opt.load_state_dict(state["representation_opt"])
        self.steps = int(state.get("representation_steps", 0))


class HoldsRepresentation:
    """What an agent holding an ``AICRepresentation`` as ``self.rep`` exposes of it, under the names the
    loops, snapshots and checkpoints read (AIC and AIC-DQN share this, not each other's methods)."""

    rep: AICRepresentation
    encoder = property(lambda self: self.rep.encoder)
    momentum = property(lambda self: self.rep.momentum)
    distillation = property(lambda self: self.rep.distillation)
    dynamics = property(lambda self: self.rep.dynamics)
    representation_opt = property(lambda self: self.rep.opt)
    frozen = property(lambda self: self.rep.frozen)
    inputs = property(lambda self: self.rep.inputs)

    def set_encoder_trainable(self, trainable: bool) -> None:
        """Freeze (policy stage) or unfreeze (representation stage) the online encoder f^o."""
        self.rep.set_encoder_trainable(trainable)

    def sync_momentum(self) -> bool:
        """Eq. 2 at a stage boundary (``momentum_update="stage"``); see ``AICRepresentation.sync_momentum``."""
        return self.rep.sync_momentum()

    def _encode(self, encoder: nn.Module, obs: Tensor) -> Tensor:
        return self.rep.encode(encoder, obs)


@contextlib.contextmanager
def _eval_mode(module: nn.Module) -> Iterator[None]:
    training = module.training
    module.eval()
    try:
        yield
    finally:
        module.train(training)


def build_heads(cfg, encoder: nn.Module, action_dim: int, obs_shape: tuple) -> tuple[nn.Module, nn.Module]:
    """AIC's representation heads for ``encoder``: topology distillation (Eq. 7-11) and the dynamics heads
    (Eq. 12-13), imported here so that building any other agent never imports them."""
    from visrep.objectives.dynamics import DynamicsHeads
    from visrep.objectives.topology import TopologyDistillation

    return (TopologyDistillation(encoder.repr_dim, cfg.distill_eps),
            DynamicsHeads(encoder.repr_dim, action_dim, tuple(obs_shape), cfg.dynamics_hidden_dim))
