"""SAC's update for MLP-only agents (states through the identity encoder) as functions of tensors.

The module path (``SAC._update_critic`` / ``_update_actor_and_alpha``) pays PyTorch's per-op dispatch,
autograd-graph building and module hooks on every one of its ~600 small ops; for 256-unit MLPs on a
CPU that overhead is as large as the arithmetic (docs/methods/sac.md, "The fast state update"). Here
the same math is three pure functions of the parameters' tensors, differentiated by ``torch.func``:

- ``functional``: those functions run eagerly. Same ops in the same order as the module path, same
  random numbers (the noise is drawn outside, in the module path's order): the same update to the
  last bit in fp32 (tests/test_mlp_update.py).
- ``compiled``: each function traced once to a graph of aten ops (``make_fx``, the ``torch.func``
  gradients inlined) and compiled by Inductor (pointwise ops fused into C++ kernels, a C++ launcher),
  then called with flat tensors: no Dynamo frame and no guards per call, which on 256-unit MLPs cost
  as much as a third of the graph itself. Float results may differ from eager in the last bits (fused
  reductions); falls back to ``functional`` with one warning line if compilation fails (no C++
  compiler, an unsupported platform, a PyTorch whose private compiler entry point moved).

``mlp_precision`` ``bf16`` runs the wide layers (both sides >= ``WIDE``, the 256 x 256 hidden layers)
in bf16 with fp32 accumulation and keeps the thin input / output layers, the losses and the
parameters in fp32; ``auto`` picks bf16 where a probe finds bf16 matmuls clearly faster than fp32 on
this device (AMX / AVX-512 BF16, GPUs), fp32 elsewhere. The optimizers, the EMA and the checkpoints
are the agent's own: this module only computes gradients.
"""

from __future__ import annotations

import functools
import sys
import time
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils._pytree import tree_flatten, tree_unflatten

from visrep.ops import squash_log_std, squashed_gaussian_log_prob

WIDE = 64  # a layer with both sides at least this wide runs in bf16 under mlp_precision bf16
UPDATE_PATHS = ("modules", "functional", "compiled")
MLP_PRECISIONS = ("fp32", "bf16", "auto")

Layers = list[tuple[Tensor, Tensor]]


def linear_layers(net: nn.Sequential) -> Layers:
    """The (weight, bias) of an ``agents.networks.mlp`` (Linear, ReLU, ..., Linear), as detached aliases
    of the parameters: they share storage, so optimizer steps and ``load_state_dict`` show through."""
    modules = list(net)
    linears = modules[0::2]
    ok = (len(modules) % 2 == 1 and all(isinstance(m, nn.Linear) and m.bias is not None for m in linears)
          and all(isinstance(m, nn.ReLU) for m in modules[1::2]))
    if not ok:
        raise TypeError(f"expected Linear, ReLU, ..., Linear with biases, got {[type(m).__name__ for m in modules]}")
    return [(m.weight.detach(), m.bias.detach()) for m in linears]


def mlp_forward(layers: Layers, x: Tensor, low: torch.dtype | None) -> Tensor:
    """relu(... relu(x W1^T + b1) ...) WL^T + bL; wide layers in ``low`` (bf16) when given."""
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        if low is not None and min(w.shape) >= WIDE:
            x = F.linear(x.to(low), w.to(low), b.to(low)).float()
        else:
            x = F.linear(x, w, b)
        if i < last:
            x = torch.relu(x)
    return x


def policy(layers: Layers, obs: Tensor, noise: Tensor, log_std_min: float, log_std_max: float,
           low: torch.dtype | None) -> tuple[Tensor, Tensor, Tensor]:
    """``SquashedGaussianActor.sample`` with the noise given: (tanh(sample), log_prob (B, 1), mean)."""
    mu, log_std = mlp_forward(layers, obs, low).chunk(2, dim=-1)
    log_std = squash_log_std(log_std, log_std_min, log_std_max)
    std = log_std.exp()
    pre_tanh = mu + noise * std
    return torch.tanh(pre_tanh), squashed_gaussian_log_prob(noise, log_std, pre_tanh), mu


def twin_q(q1: Layers, q2: Layers, z: Tensor, action: Tensor, low: torch.dtype | None) -> tuple[Tensor, Tensor]:
    za = torch.cat([z, action], dim=-1)
    return mlp_forward(q1, za, low), mlp_forward(q2, za, low)


@dataclass(frozen=True)
class Spec:
    log_std_min: float
    log_std_max: float
    target_entropy: float
    low: torch.dtype | None


def critic_grads(spec: Spec, critic: tuple[Layers, Layers], target: tuple[Layers, Layers], actor: Layers,
                 log_alpha: Tensor, obs: Tensor, action: Tensor, reward: Tensor, discount: Tensor,
                 next_obs: Tensor, noise: Tensor):
    """Gradients of SAC's critic loss sum_i (Q_i(s, a) - y)^2 / B w.r.t. both Q networks, with
    y = r + discount * (min_i Q'_i(s', a') - alpha log pi(a'|s')), a' ~ pi(s') from ``noise``.
    Returns (grads like ``critic``, loss, mean Q1, mean y)."""
    alpha = log_alpha.exp()
    with torch.no_grad():
        next_action, next_log_prob, _ = policy(actor, next_obs, noise, spec.log_std_min, spec.log_std_max, spec.low)
        tq1, tq2 = twin_q(target[0], target[1], next_obs, next_action, spec.low)
        y = reward + discount * (torch.min(tq1, tq2) - alpha * next_log_prob)

    def loss_fn(params):
        q1, q2 = twin_q(params[0], params[1], obs, action, spec.low)
        return ((q1 - y) ** 2 + (q2 - y) ** 2).sum() / obs.shape[0], q1

    grads, (loss, q1) = torch.func.grad_and_value(loss_fn, has_aux=True)(critic)
    return grads, loss, q1.mean(), y.mean()


def actor_alpha_grads(spec: Spec, actor: Layers, critic: tuple[Layers, Layers], log_alpha: Tensor, obs: Tensor,
                      noise: Tensor):
    """Gradients of the actor loss mean(alpha log pi(a|s) - min_i Q_i(s, a)) (alpha and Q held fixed)
    w.r.t. the actor, and of the temperature loss mean(alpha (-log pi - target_entropy)) w.r.t.
    log alpha. Returns (actor grads, log-alpha grad, actor loss, alpha loss, entropy)."""
    alpha = log_alpha.exp().detach()

    def actor_loss_fn(params):
        action, log_prob, _ = policy(params, obs, noise, spec.log_std_min, spec.log_std_max, spec.low)
        q1, q2 = twin_q(critic[0], critic[1], obs, action, spec.low)
        return (alpha * log_prob - torch.min(q1, q2)).mean(), log_prob

    actor_grads, (actor_loss, log_prob) = torch.func.grad_and_value(actor_loss_fn, has_aux=True)(actor)
    log_prob = log_prob.detach()

    def alpha_loss_fn(la):
        return (la.exp() * (-log_prob - spec.target_entropy)).mean()

    alpha_grad, alpha_loss = torch.func.grad_and_value(alpha_loss_fn)(log_alpha)
    return actor_grads, alpha_grad, actor_loss, alpha_loss, -log_prob.mean()


@functools.lru_cache(maxsize=8)
def bf16_speedup(device_type: str = "cpu", n: int = 256) -> float:
    """fp32 time / bf16 time of an n x n matmul on this device, best of 5 rounds of 10 (probed once per
    process and size). > 1.5 means fast bf16 (AMX / AVX-512 BF16 on a CPU; any recent GPU); ``visrep
    doctor`` prints it."""
    device = torch.device(device_type)
    times = {}
    for dtype in (torch.float32, torch.bfloat16):
        a = torch.ones(n, n, dtype=dtype, device=device)
        for _ in range(3):
            a @ a
        best = float("inf")
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(10):
                a @ a
            if device.type == "cuda":
                torch.cuda.synchronize()
            best = min(best, time.perf_counter() - start)
            if dtype == torch.bfloat16 and best > 4 * times[torch.float32]:
                break  # emulated bf16 (an AVX2-only CPU): one round says enough, more would take minutes
        times[dtype] = best
    return round(times[torch.float32] / times[torch.bfloat16], 2)


def bf16_is_fast(device_type: str = "cpu", n: int = 256) -> bool:
    """Whether bf16 matmuls of the fast state update's size run at least 1.5x as fast as fp32 here."""
    return bf16_speedup(device_type, n) >= 1.5


def resolve_precision(mlp_precision: str, device: torch.device) -> torch.dtype | None:
    """None (fp32) or torch.bfloat16 for ``mlp_precision`` fp32 | bf16 | auto on ``device``."""
    if mlp_precision == "bf16" or (mlp_precision == "auto" and bf16_is_fast(torch.device(device).type)):
        return torch.bfloat16
    return None


class MLPUpdate:
    """Gradients of SAC's three losses for an agent whose encoder is the identity, from the agent's
    own networks (aliases of their parameters). ``path``: functional | compiled."""

    def __init__(self, agent, path: str, mlp_precision: str):
        cfg = agent.cfg
        self.low = resolve_precision(mlp_precision, agent.device)
        self.spec = Spec(float(cfg.log_std_min), float(cfg.log_std_max), float(agent.target_entropy), self.low)
        self.critic_layers = (linear_layers(agent.critic.q1), linear_layers(agent.critic.q2))
        self.target_layers = (linear_layers(agent.critic_target.q1), linear_layers(agent.critic_target.q2))
        self.actor_layers = linear_layers(agent.actor.net)
        self.log_alpha = agent.log_alpha.detach()
        # the parameters in the order of the gradients' leaves
        self.critic_params = [p for q in (agent.critic.q1, agent.critic.q2) for m in q[0::2]
                              for p in (m.weight, m.bias)]
        self.actor_params = [p for m in agent.actor.net[0::2] for p in (m.weight, m.bias)]
        # the EMA's pairs, listed once (module.parameters() walks the module tree on every call)
        self.ema_targets = [p for q in self.target_layers for layer in q for p in layer]
        self.ema_sources = [p for q in self.critic_layers for layer in q for p in layer]
        self.path = path
        self.compile_seconds = 0.0  # tracing + code generation, once per function and batch shape
        self._compiled: dict = {}

    @property
    def precision_name(self) -> str:
        return "bf16" if self.low is not None else "fp32"

    @torch.no_grad()
    def soft_update_critic(self, tau: float) -> None:
        """``ops.soft_update_(critic_target, critic, tau)`` on the lists gathered once (MLPs hold no buffers)."""
        torch._foreach_lerp_(self.ema_targets, self.ema_sources, tau)

    def _call(self, which: str, static: tuple, batch: tuple) -> list[Tensor]:
        """The output leaves of ``FUNCTIONS[which](spec, *static, *batch)``, run eagerly or through the graph
        compiled for this batch shape. ``static``: the parameter aliases (the same tensors every call);
        ``batch``: this update's tensors."""
        fn = FUNCTIONS[which]
        if self.path != "compiled":
            return tree_flatten(fn(self.spec, *static, *batch))[0]
        key = (which, tuple(tuple(t.shape) for t in batch))
        entry = self._compiled.get(key)
        if entry is None:
            start = time.perf_counter()
            try:
                entry = self._compiled[key] = _compile_flat(fn, self.spec, static, batch)
            except Exception as error:  # noqa: BLE001 - any compiler failure: the eager functions are the same math
                first_line = str(error).strip().splitlines()[0][:160] if str(error).strip() else ""
                print(f"visrep: compiling the state-SAC update failed ({type(error).__name__}: {first_line}); "
                      "continuing with agent.update_path=functional (the same math, eager)", file=sys.stderr)
                self.path = "functional"
                return tree_flatten(fn(self.spec, *static, *batch))[0]
            self.compile_seconds += time.perf_counter() - start
        compiled, static_leaves = entry
        return compiled(*static_leaves, *batch)

    def critic(self, obs: Tensor, action: Tensor, reward: Tensor, discount: Tensor, next_obs: Tensor, noise: Tensor):
        """``critic_grads`` for this batch: (gradients in ``critic_params`` order, loss, mean Q1, mean target)."""
        out = self._call("critic", (self.critic_layers, self.target_layers, self.actor_layers, self.log_alpha),
                         (obs, action, reward, discount, next_obs, noise))
        n = len(self.critic_params)
        return out[:n], out[n], out[n + 1], out[n + 2]

    def actor_alpha(self, obs: Tensor, noise: Tensor):
        """``actor_alpha_grads`` for this batch (the critic as it is now, after its step): (actor gradients in
        ``actor_params`` order, log-alpha gradient, actor loss, alpha loss, entropy)."""
        out = self._call("actor", (self.actor_layers, self.critic_layers, self.log_alpha), (obs, noise))
        n = len(self.actor_params)
        return out[:n], out[n], out[n + 1], out[n + 2], out[n + 3]

    @torch.no_grad()
    def update(self, agent, batch) -> dict[str, float]:
        """SAC's ``update`` for ``agent`` (whose fast path this is): the same losses, order of steps and
        random draws (the target's next-action noise, then the actor's) as the module path, the
        gradients from ``torch.func``, fused Adam's kernel called directly (``accel.optim``)."""
        from visrep.accel.optim import adam_step
        from visrep.errors import check_finite

        cfg, size = agent.cfg, len(batch)

        def step(opt) -> None:  # SAC's clip rule (each optimizer on its own), then the fused kernel
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_([p for g in opt.param_groups for p in g["params"]
                                                if p.requires_grad], cfg.grad_clip)
            adam_step(opt)

        actor_due, target_due = agent._cadence()
        noise = torch.randn(size, agent.action_dim, device=agent.device)
        grads, loss, q, target_q = self.critic(batch.obs, batch.action, batch.reward, batch.discount, batch.next_obs,
                                               noise)
        critic_loss = loss.item()
        check_finite(critic_loss, "critic/loss", "a SAC update")
        set_grads(self.critic_params, grads)
        step(agent.critic_opt)
        metrics = {"critic/loss": critic_loss, "critic/q": q.item(), "critic/target_q": target_q.item()}
        if actor_due:
            noise = torch.randn(size, agent.action_dim, device=agent.device)
            actor_grads, alpha_grad, actor_loss, alpha_loss, entropy = self.actor_alpha(batch.obs, noise)
            actor_value, alpha_value = actor_loss.item(), alpha_loss.item()
            check_finite(actor_value, "actor/loss", "a SAC update")
            check_finite(alpha_value, "alpha/loss", "a SAC update")
            set_grads(self.actor_params, actor_grads)
            step(agent.actor_opt)
            agent.log_alpha.grad = alpha_grad
            step(agent.alpha_opt)
            metrics.update({"actor/loss": actor_value, "actor/entropy": entropy.item(),
                            "alpha/value": agent.alpha.item(), "alpha/loss": alpha_value})
        if target_due:
            self.soft_update_critic(cfg.critic_tau)  # the identity encoder has no weights to average
        return metrics

    def act(self, obs: Tensor, noise: Tensor | None) -> Tensor:
        """The policy's action for a (1, D) state in fp32 (the master weights): tanh(mean) for
        ``noise`` None, else the sample ``SquashedGaussianActor.sample`` draws from that noise."""
        if noise is None:
            return torch.tanh(mlp_forward(self.actor_layers, obs, None).chunk(2, dim=-1)[0])
        return policy(self.actor_layers, obs, noise, self.spec.log_std_min, self.spec.log_std_max, None)[0]


FUNCTIONS = {"critic": critic_grads, "actor": actor_alpha_grads}


def _compile_flat(fn, spec: Spec, static: tuple, batch: tuple):
    """``fn(spec, *static, *batch)`` traced to one graph of aten ops (``make_fx``: the ``torch.func`` gradients
    included) and compiled by Inductor (C++ kernels and, on a CPU, a C++ launcher), called with flat tensors:
    no Dynamo frame, no guards. The caller keeps the inputs' shapes, dtypes and devices fixed (one entry per
    batch shape). Returns (compiled callable returning the output leaves, static leaves)."""
    from torch._inductor import config as inductor_config
    from torch._inductor.compile_fx import compile_fx
    from torch.fx.experimental.proxy_tensor import make_fx

    static_leaves, static_spec = tree_flatten(static)
    n_static = len(static_leaves)

    def flat_fn(*xs):
        return tree_flatten(fn(spec, *tree_unflatten(list(xs[:n_static]), static_spec), *xs[n_static:]))[0]

    example = [*static_leaves, *batch]
    graph = make_fx(flat_fn)(*example)
    for node in graph.graph.nodes:  # Inductor fakes the inputs again in its own mode
        node.meta.pop("val", None)
        node.meta.pop("tensor_meta", None)
    with inductor_config.patch(cpp_wrapper=all(t.device.type == "cpu" for t in example)):
        compiled = compile_fx(graph, example)
    return compiled, static_leaves


def set_grads(params: list[Tensor], grads: list[Tensor]) -> None:
    """``p.grad = g`` for each parameter and its gradient, in order."""
    for p, g in zip(params, grads, strict=True):
        p.grad = g
