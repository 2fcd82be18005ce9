"""The CARLA adapter's pure parts on synthetic sensor data (no server, no carla package needed)."""

from __future__ import annotations

import socket
import sys

import numpy as np
import pytest

from visrep.envs import carla as adapter
from visrep.envs.carla import CarlaConfig


def synthetic_cameras(n: int = 5, size: int = 84) -> list[np.ndarray]:
    """Camera i is filled with value 10 * i + 1 in red, its column index in green, its row in blue."""
    rows, cols = np.mgrid[0:size, 0:size]
    return [np.stack([np.full((size, size), 10 * i + 1), cols, rows], -1).astype(np.uint8) for i in range(n)]


def test_five_84x84_cameras_stitch_left_to_right_into_84x420():
    cams = synthetic_cameras()
    wide = adapter.stitch_cameras(cams)
    assert wide.shape == (84, 420, 3) and wide.dtype == np.uint8, (wide.shape, wide.dtype)
    for i in range(5):  # camera i occupies columns [84 i, 84 (i + 1)), unchanged
        assert np.array_equal(wide[:, 84 * i:84 * (i + 1)], cams[i])
    assert wide[0, 83, 0] == 1 and wide[0, 84, 0] == 11 and wide[0, 84, 1] == 0  # the seam


def test_stitching_refuses_mismatched_cameras():
    cams = synthetic_cameras()
    cams[2] = cams[2][:80]
    with pytest.raises(ValueError, match="share one"):
        adapter.stitch_cameras(cams)


def test_bgra_bytes_decode_to_rgb():
    bgra = np.zeros((2, 3, 4), np.uint8)
    bgra[..., 0], bgra[..., 1], bgra[..., 2], bgra[..., 3] = 30, 20, 10, 255  # B, G, R, A
    rgb = adapter.bgra_to_rgb(bgra.tobytes(), 2, 3)
    assert rgb.shape == (2, 3, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0].tolist() == [10, 20, 30]
    with pytest.raises(ValueError, match="BGRA"):
        adapter.bgra_to_rgb(bgra.tobytes()[:-4], 2, 3)


def test_cameras_cover_300_degrees_edge_to_edge():
    assert adapter.camera_yaws(5, 60.0) == [-120.0, -60.0, 0.0, 60.0, 120.0]


def test_reward_by_hand():
    # 20 m/s along the road, 10 m/s across it: progress 20 * 0.05 = 1 m; impulse 2000 -> 0.2; |steer| 0.3
    reward = adapter.highway_reward(np.array([20.0, 10.0, 0.0]), np.array([2.0, 0.0, 0.0]), 2000.0, -0.3)
    assert reward == pytest.approx(1.0 - 0.2 - 0.3)
    # driving backwards is negative progress; the direction is normalised, not taken as given
    assert adapter.highway_reward(np.array([-10.0, 0, 0]), np.array([0.5, 0, 0]), 0.0, 0.0) == pytest.approx(-0.5)
    cfg = CarlaConfig()
    assert (cfg.dt, cfg.xi1, cfg.xi2, cfg.vehicles, cfg.frame_stack) == (0.05, 1e-4, 1.0, 20, 3)


def test_collision_impulses_add_up_by_norm():
    assert adapter.impulse_magnitude([]) == 0.0
    assert adapter.impulse_magnitude([np.array([3.0, 4.0, 0.0]), np.array([0.0, 0.0, -2.0])]) == pytest.approx(7.0)


def test_time_limit_truncates_and_collisions_terminate_only_when_asked():
    cfg = CarlaConfig(max_steps=3)
    assert adapter.episode_end(2, 0.0, cfg) == (False, False)
    assert adapter.episode_end(3, 0.0, cfg) == (False, True)
    assert adapter.episode_end(1, 500.0, cfg) == (False, False)  # DBC: penalised, not ended
    strict = CarlaConfig(max_steps=3, terminate_on_collision=True)
    assert adapter.episode_end(1, 500.0, strict) == (True, False)
    assert adapter.episode_end(3, 500.0, strict) == (True, False)  # a terminal is not also a truncation


def test_actions_map_to_throttle_steer_brake():
    assert adapter.control_from_action(np.array([0.5, -0.2])) == (0.5, -0.2, 0.0)
    assert adapter.control_from_action(np.array([-0.7, 2.0])) == (0.0, 1.0, 0.7)


def test_server_status_sees_a_listening_port_and_a_closed_one():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        port = server.getsockname()[1]
        assert adapter.server_status("127.0.0.1", port)["reachable"]
    closed = adapter.server_status("127.0.0.1", port, timeout_s=0.5)
    assert not closed["reachable"] and "CarlaUE4" in closed["detail"]


@pytest.mark.skipif("carla" in sys.modules or __import__("importlib").util.find_spec("carla") is not None,
                    reason="the carla client is installed")
def test_building_without_the_client_says_how_to_install_it():
    with pytest.raises(ImportError, match=r"pip install 'visrep\[carla\]'"):
        adapter.make_carla(CarlaConfig(), seed=0)
