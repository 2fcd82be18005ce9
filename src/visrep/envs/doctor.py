"""``visrep doctor``: can each installed suite build an env and render a frame, and how fast?"""

from __future__ import annotations

import importlib.util
import os
import time
from typing import Any

from visrep import registry

FPS_STEPS = 20  # agent steps timed per suite: enough for a stable rate, well under a second
# optional suites: registry name -> (import that proves it is installed, how to install it)
REQUIREMENTS = {
    "dmc": ("dm_control", "pip install 'visrep[dmc]'"),
    "car_racing": ("Box2D", "pip install 'visrep[box2d]'"),
    "highway": ("highway_env", "pip install 'visrep[driving]'"),
    "carla": ("carla", "pip install 'visrep[carla]' (and a CARLA server)"),
}


def check_suites() -> list[dict[str, Any]]:
    """Try every env suite in the registry and report the OpenGL backend MuJoCo will use.

    Returns:
        One dict per suite, ``{"suite": str, "ok": bool, "detail": str}``: the observation shape and
        agent steps/s (rendering included) when it works, the error text or install hint otherwise.
        The first row is ``MUJOCO_GL``.
    """
    rows = [gl_backend()]
    for name in registry.names("env"):
        module, install = REQUIREMENTS.get(name, (None, ""))
        if module is not None and importlib.util.find_spec(module) is None:
            rows.append({"suite": name, "ok": False, "detail": f"not installed: {install}"})
            continue
        rows.append(check_suite(name))
    return rows


def gl_backend() -> dict[str, Any]:
    """Which MUJOCO_GL MuJoCo will use and where the choice came from."""
    value = os.environ.get("MUJOCO_GL")
    detail = f"{value} (from the environment)" if value else "egl (visrep default; unset)"
    return {"suite": "MUJOCO_GL", "ok": True, "detail": detail}


def check_suite(name: str) -> dict[str, Any]:
    """Build the suite's default env, time ``FPS_STEPS`` random steps and render one frame."""
    try:
        cfg = registry.config_class("env", name)()
        env = registry.factory("env", name)(cfg, 0)
    except Exception as err:  # noqa: BLE001 -- the doctor reports any failure instead of raising
        return {"suite": name, "ok": False, "detail": f"{type(err).__name__}: {err}"}
    try:
        obs, _ = env.reset(seed=0)
        start = time.perf_counter()
        for _ in range(FPS_STEPS):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
        fps = FPS_STEPS / (time.perf_counter() - start)
        frame = env.render()
        detail = (
            f"obs {tuple(obs.shape)} {obs.dtype}, frame {tuple(frame.shape)}, {fps:.0f} steps/s"
        )
        return {"suite": name, "ok": True, "detail": detail}
    except Exception as err:  # noqa: BLE001 -- as above
        return {"suite": name, "ok": False, "detail": f"{type(err).__name__}: {err}"}
    finally:
        env.close()
