"""Gradient taps: how a study instrument looks at a gradient without the agent knowing it.

``tap_gradient(param, fn)`` registers ``fn``; every optimizer step that trains ``param`` calls it
between backward and clipping (``visrep/step.guarded_step`` and ``objectives/step.objective_step``
do, and so does the one agent step that accumulates several backward passes first: SAC's critic
with ``micro_batch``). ``fn(param)`` returns metrics (``{}`` when it has nothing to say yet); the step
returns them with its own, so they reach the update's metrics and the loop's rows. A tap reads, it
never writes: it cannot change a value of the run. The oscillation indicator (``oscillation.py``) is
attached this way by the run's instruments (``train/instruments.py``).

Taps are kept by parameter identity in a module-level table (not as attributes of the tensor, which
``copy.deepcopy`` would carry into a target network), and a parameter that is garbage-collected
takes its taps with it.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from typing import Any

# id(parameter) -> (a weak reference to it, its taps); a parameter that goes takes its taps with it
Tap = Callable[[Any], dict[str, float]]  # fn(param) -> metrics
_TAPS: dict[int, tuple[weakref.ref, list[Tap]]] = {}


def tap_gradient(param: Any, fn: Tap) -> Callable[[], None]:
    """Call ``fn(param)`` in every step that trains ``param``, after backward and before clipping;
    returns a function that removes the tap. ``fn`` gets the parameter as its argument: a tap that
    held it in a closure would keep it (and its model) alive."""
    key = id(param)
    entry = _TAPS.get(key)
    if entry is None or entry[0]() is not param:
        entry = (weakref.ref(param, lambda _ref, key=key: _TAPS.pop(key, None)), [])
        _TAPS[key] = entry
    entry[1].append(fn)
    return lambda: entry[1].remove(fn) if fn in entry[1] else None


def read_taps(optimizers: Sequence) -> dict[str, float]:
    """The metrics of the taps on any parameter of these optimizers (None entries skipped; frozen
    parameters included: a tap sees that no gradient came)."""
    metrics: dict[str, float] = {}
    if not _TAPS:
        return metrics
    for opt in optimizers:
        if opt is None:
            continue
        for group in opt.param_groups:
            for p in group["params"]:
                entry = _TAPS.get(id(p))
                if entry is not None and entry[0]() is p:
                    for fn in entry[1]:
                        metrics.update(fn(p))
    return metrics
