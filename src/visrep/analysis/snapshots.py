"""An eval episode's frames at chosen times, tinted green by reward (``visrep snapshots RUN_DIR``,
``commands/snapshots.py``, rebuilds the run and rolls the episode; the strip is drawn here).

The task-adaptation study's Table 3 (docs/methods/transfer.md): "the more green the agent looks, the
higher the rewards it receives at that instant". One episode with the policy mean from the run's
latest checkpoint; frame k is the render *before* agent step k, paired with that step's reward.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

GREEN = np.array([0.0, 255.0, 0.0])
GAP = 2  # white pixels between frames


def tint(frame: np.ndarray, strength: float, max_alpha: float = 0.6) -> np.ndarray:
    """Blend an RGB frame toward pure green by ``max_alpha * strength``.

    frame: uint8 (H, W, 3); strength: clipped to [0, 1] (0 leaves the frame unchanged).
    Returns uint8 (H, W, 3).
    """
    assert frame.ndim == 3 and frame.shape[-1] == 3, (
        f"tint takes (H, W, 3) frames, got {frame.shape}"
    )
    alpha = max_alpha * float(np.clip(strength, 0.0, 1.0))
    out = (1.0 - alpha) * frame.astype(np.float64) + alpha * GREEN
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def snapshot_strip(
    frames: np.ndarray,
    rewards: np.ndarray,
    reward_max: float,
    max_alpha: float = 0.6,
    gap: int = GAP,
) -> np.ndarray:
    """Tint each frame by reward / reward_max and lay them side by side on a white background.

    frames: uint8 (N, H, W, 3); rewards: (N,) step rewards; reward_max > 0: a full tint's reward.
    Returns uint8 (H, N * W + (N - 1) * gap, 3).
    """
    frames = np.asarray(frames)
    rewards = np.asarray(rewards, dtype=np.float64)
    assert frames.ndim == 4 and len(frames) == len(rewards) > 0, (frames.shape, rewards.shape)
    assert reward_max > 0, f"reward_max must be positive, got {reward_max}"
    n, h, w, _ = frames.shape
    strip = np.full((h, n * w + (n - 1) * gap, 3), 255, dtype=np.uint8)
    for i, (frame, reward) in enumerate(zip(frames, rewards)):
        strip[:, i * (w + gap) : i * (w + gap) + w] = tint(frame, reward / reward_max, max_alpha)
    return strip


def parse_times(text: str) -> list[int]:
    """``"0,100,200"`` -> [0, 100, 200] (environment frames, action repeat included)."""
    try:
        times = sorted({int(t) for t in text.split(",") if t.strip()})
    except ValueError:
        raise ValueError(
            f"--times must be comma-separated integers (frames), got {text!r}"
        ) from None
    if not times or times[0] < 0:
        raise ValueError(f"--times needs non-negative frame numbers, got {text!r}")
    return times


def run_episode(
    agent, env, steps: set[int], seed: int
) -> tuple[dict[int, np.ndarray], list[float]]:
    """One episode with the policy mean; renders only at agent steps in ``steps``.

    Returns ({step: uint8 (H, W, 3) render before that step}, the reward of every step).
    """
    obs, _ = env.reset(seed=seed)
    frames, rewards, done, k = {}, [], False, 0
    while not done:
        if k in steps:
            frames[k] = np.asarray(env.render(), dtype=np.uint8)
        obs, reward, terminated, truncated, _ = env.step(agent.act(obs, k, eval_mode=True))
        rewards.append(float(reward))
        done, k = terminated or truncated, k + 1
    return frames, rewards


def save_png(
    path: Path,
    strip: np.ndarray,
    frame_width: int,
    gap: int,
    times: list[int],
    rewards: list[float],
    min_height: int = 160,
) -> None:
    """The strip, upscaled (nearest) to at least ``min_height`` pixels, with a caption
    't=<frame> r=<reward>' under each frame (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scale = max(1, -(-min_height // strip.shape[0]))  # ceil
    big = strip.repeat(scale, axis=0).repeat(scale, axis=1)
    dpi, caption = 100, 0.3  # caption band in inches
    height, width = big.shape[0] / dpi, big.shape[1] / dpi
    fig = plt.figure(figsize=(width, height + caption), dpi=dpi)
    ax = fig.add_axes((0, caption / (height + caption), 1, height / (height + caption)))
    ax.imshow(big, interpolation="nearest", aspect="auto")
    ax.set_axis_off()
    for i, (t, r) in enumerate(zip(times, rewards)):
        centre = (i * (frame_width + gap) + frame_width / 2) / strip.shape[1]
        fig.text(
            centre,
            0.1 * caption / (height + caption),
            f"t={t} r={r:.2f}",
            ha="center",
            va="bottom",
            fontsize=8,
        )
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
