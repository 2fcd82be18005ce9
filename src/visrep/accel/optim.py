"""``adam_step(opt)``: a fused Adam's step without ``Optimizer.step``'s per-call Python (issue 19).

``torch.optim.Adam(fused=True).step()`` spends ~0.2 ms of Python (hooks, grouping by device and dtype,
state lookups) around a ~0.06 ms kernel for a 256-unit SAC critic; three such steps per update were a
sixth of the fast state-SAC update. ``adam_step`` calls the same kernel (``torch._fused_adam_``) on
lists it gathered once, so the parameters and the optimizer's state come out bit-identical to
``opt.step()`` (tests/test_mlp_update.py). Anything it does not cover (amsgrad, maximize, AdamW, a
capturable / differentiable / non-fused Adam, several devices or dtypes, an optimizer whose state is
not yet built or was reloaded, a parameter without a gradient) goes through ``opt.step()``.
"""

from __future__ import annotations

import weakref

import torch

_PLANS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _plan(opt: torch.optim.Optimizer):
    """Per group: (group, params, exp_avgs, exp_avg_sqs, steps, their base tensor), or None when the fast call
    does not apply."""
    if type(opt) is not torch.optim.Adam:
        return None
    plan = []
    for group in opt.param_groups:
        if (not group.get("fused") or group.get("amsgrad") or group.get("maximize") or group.get("capturable")
                or group.get("differentiable") or group.get("decoupled_weight_decay")):
            return None
        params = list(group["params"])
        states = [opt.state.get(p) for p in params]
        if any(not s or "exp_avg" not in s for s in states):
            return None  # state not built yet: the first step builds it
        if len({(p.device, p.dtype) for p in params}) > 1:
            return None
        steps = [s["step"] for s in states]
        if any(t.shape != () or t.dtype != steps[0].dtype or t.device != steps[0].device for t in steps):
            return None
        # the step counters as views of one tensor: one add per group instead of a loop over 0-d tensors
        counters = torch.stack(steps)
        for i, s in enumerate(states):
            s["step"] = counters[i]
        plan.append((group, params, [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states],
                     [s["step"] for s in states], counters))
    return plan


def adam_step(opt: torch.optim.Optimizer) -> None:
    """``opt.step()`` for a fused Adam whose every parameter has a gradient, through the kernel directly."""
    cached = _PLANS.get(opt)
    if cached is not None:
        plan, first_state = cached
        # load_state_dict (a resume) swaps the state tensors: gather them again
        if not plan or opt.state.get(plan[0][1][0], {}).get("exp_avg") is not first_state:
            cached = None
    if cached is None:
        plan = _plan(opt)
        if not plan:
            opt.step()
            if plan is None:
                plan = _plan(opt)  # the state exists after that first step
            if plan:
                _PLANS[opt] = (plan, plan[0][2][0])
            return
        _PLANS[opt] = (plan, plan[0][2][0])
    for group, params, exp_avgs, exp_avg_sqs, steps, counters in plan:
        grads = [p.grad for p in params]
        if any(g is None for g in grads):
            opt.step()
            return
        counters.add_(1)
        torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=float(group["lr"]),
                           beta1=float(group["betas"][0]), beta2=float(group["betas"][1]),
                           weight_decay=float(group["weight_decay"]), eps=float(group["eps"]), maximize=False,
                           grad_scale=None, found_inf=None)
