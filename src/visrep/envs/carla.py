"""CARLA highway adapter of the AIC study (Sec. 4.2; reward and cameras from DBC, Zhang et al. 2021).

docs/methods/envs.md ("CARLA"): five 60-degree roof cameras at 84x84 stitched left to right into one
84x420 frame, 3 stacked frames, 20 other vehicles on autopilot, synchronous mode at dt = 0.05 s, reward
r = v_ego . u_h * dt - xi1 * impulse - xi2 * |steer| with xi1 = 1e-4, xi2 = 1.

The pure parts (camera layout, image decoding, stitching, reward, episode end) are functions tested on
synthetic sensor data; only ``CarlaEnv`` talks to a server, through the ``carla`` client imported when
an env is built (``pip install 'visrep[carla]'``). ``server_status`` probes a server with a plain TCP
connect, so ``visrep doctor`` can say whether one is reachable without the client installed.
"""

from __future__ import annotations

import queue
import socket
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from visrep.envs.wrappers import ActionRepeat, ChannelsFirst, finish_env

CARLA_HINT = "CARLA support needs: pip install 'visrep[carla]' and a running CARLA server (docs/methods/envs.md)"


@dataclass(frozen=True)
class CarlaConfig:
    """CARLA options. Defaults: the study's highway (DBC's settings)."""

    name: str = "carla"
    host: str = "localhost"
    port: int = 2000
    timeout_s: float = 10.0
    town: str = "Town04"  # CARLA's highway map
    size: int = 84  # each camera's square image
    cameras: int = 5
    fov: float = 60.0  # degrees per camera; cameras side by side cover cameras * fov
    vehicles: int = 20  # other vehicles, on autopilot
    frame_stack: int = 3
    action_repeat: int = 1
    dt: float = 0.05  # synchronous-mode tick, seconds
    xi1: float = 1e-4  # collision impulse weight
    xi2: float = 1.0  # |steer| weight
    max_steps: int = 1000  # agent steps before the time limit (truncation)
    terminate_on_collision: bool = False  # DBC: collisions are penalised by the reward only

    def __post_init__(self) -> None:
        for key in ("size", "cameras", "frame_stack", "action_repeat", "max_steps"):
            if getattr(self, key) < 1:
                raise ValueError(f"env.{key}={getattr(self, key)} must be >= 1")
        if self.dt <= 0 or self.fov <= 0 or self.vehicles < 0:
            raise ValueError(f"env.dt={self.dt} and env.fov={self.fov} must be > 0, env.vehicles >= 0")


# ---------------------------------------------------------------- pure parts (no carla package needed)
def camera_yaws(cameras: int, fov: float) -> list[float]:
    """Yaw (degrees, 0 = straight ahead, positive = right) of each camera, left to right, edges touching.

    5 cameras of 60 degrees: [-120, -60, 0, 60, 120], 300 degrees around the car.
    """
    return [(i - (cameras - 1) / 2) * fov for i in range(cameras)]


def bgra_to_rgb(raw: bytes | np.ndarray, height: int, width: int) -> np.ndarray:
    """A CARLA ``sensor.camera.rgb`` image's raw BGRA bytes -> uint8 (height, width, 3) RGB."""
    data = np.frombuffer(raw, dtype=np.uint8) if isinstance(raw, (bytes, bytearray, memoryview)) else raw
    if data.size != height * width * 4:
        raise ValueError(f"camera image holds {data.size} bytes, expected {height}x{width}x4 BGRA")
    return np.ascontiguousarray(data.reshape(height, width, 4)[:, :, 2::-1])


def stitch_cameras(images: list[np.ndarray]) -> np.ndarray:
    """Concatenate camera images left to right: N x uint8 (H, W, 3) -> uint8 (H, N*W, 3) (the study's 84x420)."""
    if not images:
        raise ValueError("stitch_cameras needs at least one camera image")
    shapes = {tuple(image.shape) for image in images}
    if len(shapes) != 1 or len(images[0].shape) != 3:
        raise ValueError(f"camera images must share one (H, W, C) shape, got {sorted(shapes)}")
    return np.concatenate(images, axis=1)


def highway_reward(velocity: np.ndarray, highway_dir: np.ndarray, impulse: float, steer: float,
                   dt: float = 0.05, xi1: float = 1e-4, xi2: float = 1.0) -> float:
    """r = v_ego^T u_h * dt - xi1 * impulse - xi2 * |steer| (AIC Sec. 4.2, DBC's CARLA reward).

    velocity: (3,) ego velocity in m/s; highway_dir: (3,) the road's direction (normalised here);
    impulse: collision impulse magnitude this step (N*s); steer: the applied steering in [-1, 1].
    The first term is the progress along the highway in metres during one tick.
    """
    direction = np.asarray(highway_dir, np.float64)
    norm = np.linalg.norm(direction)
    if norm == 0:
        raise ValueError("highway_dir must be a non-zero vector")
    progress = float(np.dot(np.asarray(velocity, np.float64), direction / norm)) * dt
    return progress - xi1 * float(impulse) - xi2 * abs(float(steer))


def impulse_magnitude(impulses: list[np.ndarray]) -> float:
    """Sum of the norms of the collision impulses (3,) reported during one step (0 without a collision)."""
    return float(sum(np.linalg.norm(np.asarray(i, np.float64)) for i in impulses))


def episode_end(step: int, impulse: float, cfg: CarlaConfig) -> tuple[bool, bool]:
    """(terminated, truncated) after agent step ``step`` (1-based): a collision terminates only when
    configured; the time limit is a truncation, never a terminal."""
    terminated = cfg.terminate_on_collision and impulse > 0
    return bool(terminated), bool(not terminated and step >= cfg.max_steps)


def control_from_action(action: np.ndarray) -> tuple[float, float, float]:
    """Action (2,) in [-1, 1] (throttle / brake, steer) -> CARLA (throttle, steer, brake), as DBC."""
    gas, steer = (float(np.clip(a, -1.0, 1.0)) for a in np.asarray(action).reshape(2))
    return max(gas, 0.0), steer, max(-gas, 0.0)


def server_status(host: str = "localhost", port: int = 2000, timeout_s: float = 1.0) -> dict[str, Any]:
    """Whether a CARLA server listens at host:port (TCP connect; no client package needed)."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return {"reachable": True, "detail": f"a server answers at {host}:{port}"}
    except OSError as err:
        return {"reachable": False, "detail": f"no CARLA server at {host}:{port} ({err.__class__.__name__}); "
                                              "start one with ./CarlaUE4.sh -RenderOffScreen"}


# ---------------------------------------------------------------- the client wiring
class CarlaEnv(gymnasium.Env):
    """Ego vehicle with five roof cameras and a collision sensor on a CARLA server, synchronous mode.

    Observations uint8 (H, cameras * H, 3) HWC (``make_carla`` turns them CHW and stacks them).
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, cfg: CarlaConfig):
        try:
            import carla
        except ImportError:
            raise ImportError(CARLA_HINT) from None
        self.carla, self.cfg = carla, cfg
        self.client = carla.Client(cfg.host, cfg.port)
        self.client.set_timeout(cfg.timeout_s)
        self.world = self.client.load_world(cfg.town)
        settings = self.world.get_settings()
        settings.synchronous_mode, settings.fixed_delta_seconds = True, cfg.dt
        self.world.apply_settings(settings)
        self.traffic = self.client.get_trafficmanager()
        self.traffic.set_synchronous_mode(True)
        self.observation_space = spaces.Box(0, 255, (cfg.size, cfg.cameras * cfg.size, 3), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.actors: list[Any] = []
        self._last = np.zeros(self.observation_space.shape, np.uint8)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._destroy()
        carla, world, cfg = self.carla, self.world, self.cfg
        blueprints = world.get_blueprint_library()
        spawns = world.get_map().get_spawn_points()
        order = self.np_random.permutation(len(spawns))
        self.ego = world.spawn_actor(blueprints.find("vehicle.tesla.model3"), spawns[order[0]])
        self.actors.append(self.ego)
        cars = blueprints.filter("vehicle.*")
        for index in order[1:1 + cfg.vehicles]:
            car = world.try_spawn_actor(cars[int(self.np_random.integers(len(cars)))], spawns[index])
            if car is not None:
                car.set_autopilot(True, self.traffic.get_port())
                self.actors.append(car)
        self.images: list[queue.Queue] = []
        camera = blueprints.find("sensor.camera.rgb")
        for key, value in (("image_size_x", cfg.size), ("image_size_y", cfg.size), ("fov", cfg.fov)):
            camera.set_attribute(key, str(value))
        for yaw in camera_yaws(cfg.cameras, cfg.fov):
            mount = carla.Transform(carla.Location(x=0.8, z=1.7), carla.Rotation(yaw=yaw))
            sensor = world.spawn_actor(camera, mount, attach_to=self.ego)
            images: queue.Queue = queue.Queue()
            sensor.listen(images.put)
            self.images.append(images)
            self.actors.append(sensor)
        self.collisions: queue.Queue = queue.Queue()
        collision = world.spawn_actor(blueprints.find("sensor.other.collision"), carla.Transform(), attach_to=self.ego)
        collision.listen(lambda event: self.collisions.put(event.normal_impulse))
        self.actors.append(collision)
        self.steps = 0
        world.tick()
        return self._observe(), {}

    def step(self, action):
        throttle, steer, brake = control_from_action(action)
        self.ego.apply_control(self.carla.VehicleControl(throttle=throttle, steer=steer, brake=brake))
        self.world.tick()
        obs = self._observe()
        impulses = []
        while not self.collisions.empty():
            v = self.collisions.get_nowait()
            impulses.append((v.x, v.y, v.z))
        impulse = impulse_magnitude(impulses)
        v = self.ego.get_velocity()
        road = self.world.get_map().get_waypoint(self.ego.get_location()).transform.get_forward_vector()
        reward = highway_reward((v.x, v.y, v.z), (road.x, road.y, road.z), impulse, steer, self.cfg.dt,
                                self.cfg.xi1, self.cfg.xi2)
        self.steps += 1
        terminated, truncated = episode_end(self.steps, impulse, self.cfg)
        return obs, reward, terminated, truncated, {"impulse": impulse}

    def _observe(self) -> np.ndarray:
        size = self.cfg.size
        frames = [bgra_to_rgb(bytes(q.get(timeout=self.cfg.timeout_s).raw_data), size, size) for q in self.images]
        self._last = stitch_cameras(frames)
        return self._last

    def render(self) -> np.ndarray:
        return self._last

    def _destroy(self) -> None:
        for actor in reversed(self.actors):
            if hasattr(actor, "stop"):
                actor.stop()
            actor.destroy()
        self.actors = []

    def close(self) -> None:
        self._destroy()
        settings = self.world.get_settings()
        settings.synchronous_mode = False
        self.world.apply_settings(settings)


def make_carla(cfg: CarlaConfig, seed: int) -> gymnasium.Env:
    """The CARLA highway with uint8 (frame_stack * 3, size, cameras * size) observations (9, 84, 420)."""
    env = ActionRepeat(ChannelsFirst(CarlaEnv(cfg)), cfg.action_repeat)
    env = finish_env(env, cfg.frame_stack, cfg.action_repeat, seed)
    env.reset(seed=seed)
    return env
