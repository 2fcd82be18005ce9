"""Catalogue of bad inputs through the real CLI (issue 17): each is exit status 2 and one stderr line
naming the key or file, never a traceback; and nothing a user may have downloaded is unpickled."""

from __future__ import annotations

import builtins
import json
import pickle
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
import yaml

from visrep import cli, config, registry
from visrep.envs.fake import FakeConfig, make_fake

FAST = ["progress=false", "tensorboard=false", "torch_threads=1"]


def _run(capsys, *argv: str) -> tuple[int, list[str]]:
    """Exit status and the stderr lines that are not the run-dir notice."""
    status = cli.main(list(argv))
    err = capsys.readouterr().err
    return status, [line for line in err.splitlines() if line.strip() and not line.startswith("run dir: ")]


def _train(tmp_path: Path, *overrides: str) -> tuple[str, ...]:
    return ("train", "debug", f"runs_dir={tmp_path / 'runs'}", *FAST, *overrides)


def _run_dir(tmp_path: Path, *overrides: str) -> Path:
    """A run dir with a valid config.yaml and nothing else."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    config.save(config.load("debug", [f"runs_dir={tmp_path / 'runs'}", *FAST, *overrides]), run_dir / "config.yaml")
    return run_dir


def _file(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def _npz(tmp_path: Path, **arrays) -> Path:
    path = tmp_path / "frames.npz"
    np.savez(path, **arrays)
    return path


def _valid_frames(frames: np.ndarray) -> dict:
    n = len(frames)
    return {"frames": frames, "actions": np.zeros((n, 3), np.float32), "rewards": np.zeros(n, np.float32),
            "episode_starts": np.eye(1, n, dtype=bool)[0], "meta": np.array('{"frame_skip": 1, "frame_stack": 1}')}


def _pretrain(path: Path) -> tuple[str, ...]:
    return ("pretrain", "carracing/pretrain-vae-quick", f"pretrain.dataset={path}", f"runs_dir={path.parent / 'runs'}",
            *FAST)


# --- custom envs that emit NaN ------------------------------------------------------------------
class _NanEnv(gymnasium.Wrapper):
    def __init__(self, env: gymnasium.Env, where: str, after: int = 3):
        super().__init__(env)
        self.where, self.after, self.steps = where, after, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        if self.steps >= self.after:
            if self.where == "reward":
                reward = float("nan")
            else:
                obs = np.full_like(obs, np.nan, dtype=np.float32)
        return obs, reward, terminated, truncated, info


def _nan_reward(cfg: FakeConfig, seed: int) -> gymnasium.Env:
    return _NanEnv(make_fake(FakeConfig(from_pixels=cfg.from_pixels, frame_stack=cfg.frame_stack), seed), "reward")


def _nan_obs(cfg: FakeConfig, seed: int) -> gymnasium.Env:
    env = make_fake(FakeConfig(from_pixels=False, frame_stack=cfg.frame_stack), seed)
    return _NanEnv(env, "obs")


@pytest.fixture
def nan_envs():
    registry.register("env", "nan_reward", FakeConfig, _nan_reward)
    registry.register("env", "nan_obs", FakeConfig, _nan_obs)
    yield
    registry.TABLES["env"].pop("nan_reward")
    registry.TABLES["env"].pop("nan_obs")


PPO = ["paradigm=on_policy", "env.from_pixels=false", "env.frame_stack=1", "encoder.name=identity", "agent.name=ppo",
       "agent.hidden_dim=16", "agent.batch_size=20", "agent.rollout_steps=40", "frames=200", "eval_every_frames=200"]

# (case id, argv builder (tmp_path) -> argv, words the one line must hold)
CASES = [
    ("unknown-command", lambda t: ("trian",), ["trian", "train"]),
    ("unknown-preset", lambda t: ("train", "nosuchpreset"), ["nosuchpreset", "visrep list"]),
    ("unknown-key", lambda t: _train(t, "agent.batchsize=3"), ["agent.batchsize", "batch_size"]),
    ("unknown-top-key", lambda t: _train(t, "framez=10"), ["framez", "frames"]),
    ("override-no-equals", lambda t: _train(t, "seed3"), ["seed3", "key=value"]),
    ("wrong-type-int", lambda t: _train(t, "frames=abc"), ["frames", "integer"]),
    ("wrong-type-bool", lambda t: _train(t, "tensorboard=maybe"), ["tensorboard", "true or false"]),
    ("wrong-type-float", lambda t: _train(t, "agent.actor_lr=fast"), ["agent.actor_lr", "number"]),
    ("bad-literal", lambda t: _train(t, "precision=fp8"), ["precision", "fp32"]),
    ("unknown-env", lambda t: _train(t, "env.name=nosuch"), ["nosuch"]),
    ("unknown-agent", lambda t: _train(t, "agent.name=nosuch"), ["nosuch"]),
    ("unknown-paradigm", lambda t: _train(t, "paradigm=nosuch"), ["nosuch"]),
    ("agent-outside-its-paradigm", lambda t: _train(t, "agent.name=ppo"), ["agent.name=ppo", "paradigm=on_policy"]),
    ("paradigm-without-its-agent", lambda t: _train(t, "paradigm=alternating"),
     ["agent.name=sac", "paradigm=off_policy"]),
    ("zero-batch", lambda t: _train(t, "agent.batch_size=0"), ["agent.batch_size"]),
    ("negative-batch", lambda t: _train(t, "agent.batch_size=-4"), ["agent.batch_size"]),
    ("zero-hidden", lambda t: _train(t, "agent.hidden_dim=0"), ["agent.hidden_dim"]),
    ("zero-channels", lambda t: _train(t, "encoder.channels=0"), ["encoder.channels"]),
    ("zero-capacity", lambda t: _train(t, "replay.capacity=0"), ["replay.capacity"]),
    ("zero-n-step", lambda t: _train(t, "replay.n_step=0"), ["replay.n_step"]),
    ("zero-frames", lambda t: _train(t, "frames=0"), ["frames"]),
    ("negative-eval-episodes", lambda t: _train(t, "eval_episodes=-1"), ["eval_episodes"]),
    ("zero-env-size", lambda t: _train(t, "env.size=0"), ["env.size"]),
    ("zero-ppo-rollout", lambda t: _train(t, *PPO[:5], "agent.rollout_steps=0"), ["agent.rollout_steps"]),
    ("malformed-preset-yaml", lambda t: ("train", str(_file(t, "bad.yaml", b"agent: [1, 2\n"))), ["bad.yaml", "YAML"]),
    ("preset-not-mapping", lambda t: ("train", str(_file(t, "list.yaml", b"- 1\n- 2\n"))), ["list.yaml", "mapping"]),
    ("preset-self-base", lambda t: ("train", str(_file(t, "loop.yaml", f"base: {t / 'loop.yaml'}\n".encode()))),
     ["loop.yaml", "base"]),
    ("eval-no-config", lambda t: ("eval", str(t)), ["{tmp}", "config.yaml"]),
    ("resume-no-config", lambda t: ("train", "--resume", str(t)), ["{tmp}", "config.yaml"]),
    ("resume-no-checkpoints", lambda t: ("train", "--resume", str(_run_dir(t))), ["checkpoint"]),
    ("eval-no-checkpoints", lambda t: ("eval", str(_run_dir(t))), ["checkpoint"]),
    ("runs-dir-unwritable", lambda t: _train(t, "runs_dir=/proc/x"), ["/proc/x"]),
    ("weights-not-safetensors", lambda t: _train(t, f"encoder.weights={_file(t, 'w.safetensors', b'garbage' * 9)}"),
     ["w.safetensors"]),
    ("weights-not-torch", lambda t: _train(t, f"encoder.weights={_file(t, 'w.pt', b'garbage' * 9)}"), ["w.pt"]),
    ("weights-missing", lambda t: _train(t, f"encoder.weights={t / 'none.pt'}"), ["none.pt"]),
    ("encoder-checkpoint-missing", lambda t: _train(t, f"encoder.checkpoint={t / 'none'}"), ["none"]),
    ("pretrain-missing-dataset", lambda t: _pretrain(t / "none.npz"), ["none.npz", "visrep collect"]),
    ("pretrain-garbage-npz", lambda t: _pretrain(_file(t, "g.npz", b"garbage" * 9)), ["g.npz"]),
    ("pretrain-npz-lacks-arrays", lambda t: _pretrain(_npz(t, frames=np.zeros((4, 1, 8, 8), np.uint8))),
     ["frames.npz", "actions"]),
    ("pretrain-npz-wrong-dtype", lambda t: _pretrain(_npz(t, **_valid_frames(np.zeros((12, 1, 96, 96), np.float32)))),
     ["frames.npz", "uint8"]),
    ("pretrain-npz-wrong-shape", lambda t: _pretrain(_npz(t, **_valid_frames(np.zeros((12, 96, 96), np.uint8)))),
     ["frames.npz"]),
    ("imitate-dataset-missing", lambda t: ("train", "imitation/cartpole_swingup-bc-quick",
                                           f"imitate.dataset={t / 'nodemos'}", f"runs_dir={t}", *FAST), ["nodemos"]),
    ("imitate-dataset-not-demos", lambda t: ("train", "imitation/cartpole_swingup-bc-quick",
                                             f"imitate.dataset={_npz(t, x=np.zeros(3))}", f"runs_dir={t}", *FAST),
     ["frames.npz"]),
    ("nan-reward-off-policy", lambda t: _train(t, "env.name=nan_reward", "seed_frames=20"), ["nan_reward", "reward"]),
    ("nan-obs-off-policy", lambda t: _train(t, "env.name=nan_obs", "env.from_pixels=false", "encoder.name=identity",
                                            "agent.augment=none", "seed_frames=20"), ["nan_obs", "observation"]),
    ("nan-reward-on-policy", lambda t: _train(t, *PPO, "env.name=nan_reward"), ["nan_reward", "reward"]),
    ("nan-obs-on-policy", lambda t: _train(t, *PPO, "env.name=nan_obs"), ["nan_obs", "observation"]),
]


@pytest.mark.parametrize("case, argv, words", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_naming_it(case, argv, words, tmp_path, capsys, nan_envs, one_thread):
    status, lines = _run(capsys, *argv(tmp_path))
    assert status == 2, (case, lines)
    assert len(lines) == 1, lines
    for word in words:
        assert word.format(tmp=tmp_path) in lines[0], (word, lines[0])


def test_run_config_with_a_python_tag_is_one_line_and_runs_nothing(tmp_path, capsys):
    run_dir = _run_dir(tmp_path)
    marker = tmp_path / "marker"
    text = (run_dir / "config.yaml").read_text()
    (run_dir / "config.yaml").write_text(f"seed: !!python/object/apply:os.system ['touch {marker}']\n{text}")
    for argv in (("train", "--resume", str(run_dir)), ("eval", str(run_dir))):
        status, lines = _run(capsys, *argv)
        assert status == 2 and len(lines) == 1 and "config.yaml" in lines[0], lines
    assert not marker.exists()


def test_garbage_checkpoint_is_one_line_naming_it(tmp_path, capsys):
    run_dir = _run_dir(tmp_path)
    (run_dir / "checkpoints").mkdir()
    bad = _file(run_dir / "checkpoints", "step_0000000500.pt", b"garbage" * 9)
    for argv in (("train", "--resume", str(run_dir)), ("eval", str(run_dir))):
        status, lines = _run(capsys, *argv)
        assert status == 2 and len(lines) == 1 and bad.name in lines[0], lines


def test_weights_with_wrong_keys_or_shapes_name_them(tmp_path, capsys):
    wrong_keys = tmp_path / "keys.pt"
    torch.save({"nothing.weight": torch.zeros(3)}, wrong_keys)
    status, lines = _run(capsys, *_train(tmp_path, f"encoder.weights={wrong_keys}"))
    assert status == 2 and len(lines) == 1 and "nothing.weight" in lines[0], lines
    from visrep.encoders import make_encoder

    encoder = make_encoder(config.load("debug").encoder, (6, 16, 16))
    shapes = {k: torch.zeros(*v.shape, 2) for k, v in encoder.trunk.state_dict().items()}
    wrong_shapes = tmp_path / "shapes.pt"
    torch.save(shapes, wrong_shapes)
    status, lines = _run(capsys, *_train(tmp_path, f"encoder.weights={wrong_shapes}"))
    assert status == 2 and len(lines) == 1 and "shape" in lines[0], lines


def test_missing_optional_package_is_one_line_naming_the_install(tmp_path, capsys, monkeypatch):
    real_import = builtins.__import__

    def no_dm_control(name, *args, **kwargs):
        if name.split(".")[0] in ("dm_control", "mujoco"):
            raise ImportError(f"No module named '{name}'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dm_control)
    status, lines = _run(capsys, *_train(tmp_path, "env.name=dmc"))
    assert status == 2 and len(lines) == 1 and "pip install 'visrep[dmc]'" in lines[0], lines


# --- nothing downloaded is unpickled --------------------------------------------------------------
class _Evil:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_nothing_a_user_downloaded_is_unpickled(tmp_path):
    from visrep import checkpoint
    from visrep.data.datasets import DatasetError, FrameDataset
    from visrep.data.demos import DemosError
    from visrep.data.minari_io import CARD_FIELDS, load_demos
    from visrep.encoders.base import read_weights
    from visrep.errors import CheckpointError

    marker = tmp_path / "marker"
    payload = pickle.dumps(_Evil(marker))
    evil = tmp_path / "evil.pt"
    torch.save({"state_dict": {"w": _Evil(marker)}}, evil)
    with pytest.raises(CheckpointError, match="evil.pt"):
        checkpoint.load(evil)
    with pytest.raises(ValueError, match="evil.pt"):
        read_weights(evil)
    frames = tmp_path / "evil.npz"
    np.savez(frames, **{**_valid_frames(np.zeros((4, 1, 8, 8), np.uint8)), "frames": np.array([_Evil(marker)])})
    with pytest.raises(DatasetError, match="evil.npz"):
        FrameDataset.load(frames)
    demos = tmp_path / "demos"
    (demos / "evil" / "data").mkdir(parents=True)
    (demos / "card.json").write_bytes(payload)
    with pytest.raises(DemosError, match="card.json"):
        load_demos(demos)
    (demos / "card.json").write_text(json.dumps({**dict.fromkeys(CARD_FIELDS, 0), "dataset_id": "evil"}))
    for name in ("metadata.json", "main_data.hdf5"):
        (demos / "evil" / "data" / name).write_bytes(payload)
    with pytest.raises(DemosError, match="evil"):
        load_demos(demos)
    assert not marker.exists()
    pickle.loads(payload)  # the files really run code when unpickled
    assert marker.exists()


def test_yaml_tag_run_config_is_refused_by_safe_load(tmp_path):
    with pytest.raises(yaml.YAMLError):
        yaml.safe_load("a: !!python/object/apply:os.system ['true']")
