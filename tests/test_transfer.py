"""Cross-task transfer (docs/methods/transfer.md): exactly the named parts (and their targets) are
loaded, the rest stays freshly initialised, shape mismatches and unknown parts are refused."""

from __future__ import annotations

import json

import pytest

from joint_helpers import OBS_SHAPE, clone_params, same_params, tiny_agent
from visrep import checkpoint
from visrep.objectives.curl import CURLConfig, make_curl
from visrep.transfer import TransferError, init_from

STATE_SHAPE = (10,)


pytestmark = pytest.mark.usefixtures("one_thread")


def save_run(tmp_path, agent, frame=3000):
    run_dir = tmp_path / "source"
    checkpoint.save(run_dir, frame, {"agent": agent.state_dict(), "counters": {"frame": frame}})
    return run_dir


def snapshot(agent) -> dict:
    return {
        k: clone_params(getattr(agent, k))
        for k in ("encoder", "encoder_target", "critic", "critic_target", "actor")
    }


@pytest.mark.parametrize("obs_shape", [STATE_SHAPE, OBS_SHAPE])
def test_loads_exactly_the_named_parts(tmp_path, obs_shape):
    source = tiny_agent(obs_shape=obs_shape, seed=1)
    run_dir = save_run(tmp_path, source)
    fresh = tiny_agent(obs_shape=obs_shape, seed=2)
    before, alpha = snapshot(fresh), fresh.log_alpha.item()
    record = init_from(fresh, str(run_dir), "critic,encoder", record_dir=tmp_path / "run")
    src = snapshot(source)
    for key in ("critic", "critic_target", "encoder", "encoder_target"):
        assert same_params(
            getattr(fresh, key), src[key if "target" not in key else key.split("_")[0]]
        )
    assert same_params(fresh.actor, before["actor"])  # not named: left as freshly initialised
    assert not same_params(fresh.actor, src["actor"])  # seeds differ: loading it would show
    assert fresh.log_alpha.item() == alpha
    written = json.loads((tmp_path / "run" / "init_from.json").read_text())
    assert written == record
    assert record["parts"] == ["critic", "encoder"] and record["frame"] == 3000
    assert record["checkpoint"].endswith("step_0000003000.pt")
    assert set(record["targets"]) == {"critic_target", "encoder_target"}


def test_actor_only_leaves_the_critic(tmp_path):
    source = tiny_agent(seed=1)
    fresh = tiny_agent(seed=2)
    before = snapshot(fresh)
    path = checkpoint.latest(save_run(tmp_path, source))
    init_from(fresh, str(path), "actor")  # a checkpoint file works as well as a run dir
    assert same_params(fresh.actor, clone_params(source.actor))
    for key in ("encoder", "encoder_target", "critic", "critic_target"):
        assert same_params(getattr(fresh, key), before[key])


def test_shape_mismatch_names_part_tensor_and_shapes(tmp_path):
    run_dir = save_run(tmp_path, tiny_agent(obs_shape=STATE_SHAPE, hidden_dim=16))
    fresh = tiny_agent(obs_shape=STATE_SHAPE, hidden_dim=32)
    before = snapshot(fresh)
    with pytest.raises(TransferError) as err:
        init_from(fresh, str(run_dir), "encoder,actor,critic")
    message = str(err.value)
    assert "\n" not in message
    assert "part 'actor'" in message and "net.0.weight" in message
    assert "(16, 10)" in message and "(32, 10)" in message
    for key, value in before.items():  # nothing was loaded, not even the parts before the bad one
        assert same_params(getattr(fresh, key), value)


def test_pixel_encoder_mismatch(tmp_path):
    run_dir = save_run(tmp_path, tiny_agent(obs_shape=(6, 16, 16)))
    with pytest.raises(TransferError, match=r"part 'encoder' tensor 'trunk.convs.0.weight'"):
        init_from(tiny_agent(), str(run_dir), "encoder")


def test_unknown_part_lists_the_valid_ones(tmp_path):
    run_dir = save_run(tmp_path, tiny_agent())
    with pytest.raises(TransferError, match="valid parts: encoder, actor, critic"):
        init_from(tiny_agent(), str(run_dir), "encoder,decoder")
    with pytest.raises(TransferError, match="not in"):  # a part the source run did not have
        init_from(
            tiny_agent(lambda e: make_curl(CURLConfig(), e, OBS_SHAPE, (2,))),
            str(run_dir),
            "objective",
        )


def test_missing_source(tmp_path):
    with pytest.raises(TransferError, match="no checkpoint"):
        (tmp_path / "empty").mkdir()
        init_from(tiny_agent(), str(tmp_path / "empty"), "encoder")
    with pytest.raises(TransferError, match="no such run dir"):
        init_from(tiny_agent(), str(tmp_path / "nowhere"), "encoder")


def test_curl_key_encoder_follows_a_loaded_encoder(tmp_path):
    def curl(encoder):
        return make_curl(CURLConfig(), encoder, OBS_SHAPE, (2,))

    source = tiny_agent(curl, seed=1)
    fresh = tiny_agent(curl, seed=2)
    record = init_from(fresh, str(save_run(tmp_path, source)), "encoder")
    assert same_params(fresh.objective.key_encoder, clone_params(source.encoder))
    assert "objective" in record["targets"]


def test_seed_folder_and_placeholder(tmp_path):
    """Presets name ``runs/<source>/seed{seed}``: the newest run of that seed with a checkpoint."""
    source = tiny_agent(seed=1)
    seed_dir = tmp_path / "runs" / "walker_stand" / "seed3"
    for stamp, frame in (("20260101-000000", 1000), ("20260102-000000", 2000)):
        (seed_dir / stamp).mkdir(parents=True)
        (seed_dir / stamp / "config.yaml").write_text("seed: 3\n")
        checkpoint.save(
            seed_dir / stamp, frame, {"agent": source.state_dict(), "counters": {"frame": frame}}
        )
    (seed_dir / "20260103-000000").mkdir()  # newest, but crashed before its first checkpoint
    (seed_dir / "20260103-000000" / "config.yaml").write_text("seed: 3\n")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.yaml").write_text("seed: 3\n")
    template = str(tmp_path / "runs" / "walker_stand" / "seed{seed}")
    record = init_from(tiny_agent(seed=2), template, "encoder", record_dir=run_dir)
    assert record["frame"] == 2000 and "20260102-000000" in record["checkpoint"]
    assert init_from(tiny_agent(seed=2), template, "critic", seed=3)["frame"] == 2000
    with pytest.raises(TransferError, match="placeholder"):
        init_from(tiny_agent(seed=2), template, "critic")


def test_temperature_transfers_only_when_named(tmp_path):
    source = tiny_agent(seed=1)
    with __import__("torch").no_grad():
        source.log_alpha.fill_(-4.5)  # a trained agent's small temperature
    run_dir = save_run(tmp_path, source)
    fresh = tiny_agent(seed=2)
    init_from(fresh, str(run_dir), "actor")
    assert fresh.log_alpha.item() != -4.5  # not named: init_temperature
    init_from(fresh, str(run_dir), "actor,log_alpha")
    assert fresh.log_alpha.item() == -4.5 and fresh.log_alpha.requires_grad
    with pytest.raises(TransferError, match="valid parts: encoder, actor, critic, log_alpha"):
        init_from(fresh, str(run_dir), "alpha")


def test_drqv2_head_target_is_synced_on_transfer(tmp_path):
    """DrQ-v2's target is a copy of the encoder's head: loading the encoder must refresh it."""
    import torch

    from joint_helpers import ACTION_SPACE, tiny_encoder
    from visrep.agents.drqv2 import DrQv2Config, make_drqv2

    def drqv2(seed):
        torch.manual_seed(seed)
        return make_drqv2(DrQv2Config(batch_size=8, hidden_dim=16), tiny_encoder(OBS_SHAPE), OBS_SHAPE,
                          ACTION_SPACE, torch.device("cpu"))

    source, fresh = drqv2(1), drqv2(2)
    run_dir = save_run(tmp_path, source)
    assert not same_params(fresh.head_target, clone_params(source.encoder.head))
    record = init_from(fresh, str(run_dir), "encoder,critic")
    assert same_params(fresh.head_target, clone_params(source.encoder.head))
    assert same_params(fresh.critic_target, clone_params(source.critic))
    assert set(record["targets"]) == {"head_target", "critic_target"}


def test_the_task_adaptation_presets_build_their_six_layer_encoder_and_sacae_decoder():
    """transfer/* pixel presets: six 3x3 convs (84 -> 41 -> 31 maps), a 4-deconv decoder that still gives
    back 84x84 frames; the SAC-AE reproduction presets keep four (docs/methods/transfer.md)."""
    import torch
    from gymnasium import spaces

    from visrep import config
    from visrep.train.builders import build_agent

    cfg = config.load("transfer/walker_walk-sacae-quick", ["device=cpu", "precision=fp32"])
    assert cfg.encoder.depth == 6 and config.load("dmc/walker_walk-sacae").encoder.depth == 4
    agent = build_agent(cfg, (9, 84, 84), spaces.Box(-1, 1, (6,)), torch.device("cpu"))
    convs = [m for m in agent.encoder.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == 6
    obs = torch.randint(0, 256, (2, 9, 84, 84), dtype=torch.uint8)
    z = agent.encoder(obs)
    assert z.shape == (2, 50)
    assert agent.objective.decoder(z).shape[-2:] == (84, 84)
