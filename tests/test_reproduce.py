"""visrep reproduce: every study item's plan builds at both scales; the plan and its cost are listed first."""

import pytest
import yaml

from visrep import cli
from visrep.commands import reproduce, studies
from visrep.errors import ConfigError


@pytest.mark.parametrize("scale", ["quick", "paper"])
def test_every_item_plans_at_both_scales(scale):
    for item in reproduce.STUDIES:
        spec, trials = reproduce.plan(item, scale)
        assert trials and all(t["frames"] > 0 for t in trials), item
    with pytest.raises(ConfigError, match="did you mean 'debug/augment'"):
        reproduce.plan("debug/augmnt", "quick")


def test_dry_run_lists_the_sweep_and_its_cost_from_earlier_speeds(tmp_path, capsys):
    earlier = tmp_path / "runs" / "debug-agent.augment=shift" / "seed1"
    earlier.mkdir(parents=True)
    (earlier / "config.yaml").write_text(yaml.safe_dump({"run_name": "debug-agent.augment=shift"}))
    (earlier / "train.csv").write_text("frame,fps\n250,50\n500,100\n750,300\n")  # median 100, mean 150
    assert cli.main(["reproduce", "debug/augment", "--dry-run", "--runs", str(tmp_path / "runs"),
                     "--out", str(tmp_path / "sw")]) == 0
    err = capsys.readouterr().err
    assert "will run: visrep sweep debug --seeds 1-3 agent.augment=shift,none" in err
    assert "debug: 6 trials, 9000 frames, ~0.03 h at 100 fps" in err  # 9000 / 100 / 3600 = 0.025 h
    assert not (tmp_path / "sw").exists()  # a dry run starts nothing


# ---------------------------------------------------------------- staged items (expert -> pretrain -> sweeps)
RESNET = ["encoder.name=resnet", "encoder.width=4", "encoder.feature_dim=0"]  # the fake pretrain presets' encoder


def staged_item(cache, pretrain_extra: str = "") -> dict:
    """expert demos -> two encoders on them -> BC over both encoders (a comma-joined output) + kNN."""
    demos, cached = "imitate.dataset={expert}", f"imitate.cache_dir={cache}"
    stages = [
        studies.stage("expert", "expert", ["imitation/fake-expert-debug"]),
        studies.stage("pretrain", "pretrain", ["imitation/pretrain-byol-fake-debug",
                                               "imitation/pretrain-simclr-fake-debug"],
                      ["pretrain.dataset={expert}" + pretrain_extra]),
        studies.stage("bc", "sweep", ["imitation/fake-bc-debug"],
                      [demos, "encoder.checkpoint={pretrain}", *RESNET, cached]),
        studies.stage("knn", "sweep", ["imitation/fake-knn-debug"], [demos, cached]),
    ]
    return {"about": "fake-env staged test item", "report": ["--imitation-table"], "quick": {"stages": stages},
            "paper": {"stages": stages}}


def run_files(out):
    return sorted(str(p) for p in out.rglob("config.yaml"))


def test_placeholders_resolve_to_earlier_outputs_and_several_are_comma_joined():
    outputs = {"expert": ["e"], "pretrain": ["a", "b", "c"], "stand": ["s"]}
    assert reproduce.resolve(["imitate.dataset={expert}", "encoder.checkpoint={pretrain}", "frames=5",
                              "init_from={stand}/seed{seed}", "pretrain.dataset={pretrain}/demos"], outputs) == [
        "imitate.dataset=e", "encoder.checkpoint=a,b,c", "frames=5", "init_from=s/seed{seed}",
        "pretrain.dataset=a/demos,b/demos,c/demos"]
    with pytest.raises(ConfigError, match="names stage 'pretrian', which is not an earlier stage"):
        reproduce.resolve(["encoder.checkpoint={pretrian}"], outputs)
    with pytest.raises(ConfigError, match="two stages with several outputs"):
        reproduce.resolve(["x={pretrain}-{pretrain2}"], {**outputs, "pretrain2": ["d", "e"]})


def test_dry_run_lists_every_stage_with_placeholders_and_cost(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(reproduce.STUDIES, "test/staged", staged_item(tmp_path / "cache"))
    out = tmp_path / "out"
    assert cli.main(["reproduce", "test/staged", "--dry-run", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"will run: visrep expert imitation/fake-expert-debug runs_dir={out / 'expert'}" in err
    for preset in ("byol", "simclr"):
        assert (f"then:     visrep pretrain imitation/pretrain-{preset}-fake-debug pretrain.dataset=<output of stage "
                f"expert> runs_dir={out / 'pretrain'}") in err
    assert ("then:     visrep sweep imitation/fake-bc-debug --seeds 1 imitate.dataset=<output of stage expert> "
            "encoder.checkpoint=<output of stage pretrain>") in err
    assert "then:     visrep sweep imitation/fake-knn-debug --seeds 1" in err
    assert f"then:     visrep report {out / 'bc'} {out / 'knn'} --out {out / 'report'} --imitation-table" in err
    assert "imitation/pretrain-byol-fake-debug: pretraining, 2 epochs" in err
    assert "imitation/fake-expert-debug: 1 trials, 300 frames" in err
    assert "imitation/fake-bc-debug: 2 trials, 400 frames" in err  # one trial per pretrained encoder
    assert "imitation/fake-knn-debug: 1 trials, evaluation only" in err
    assert not out.exists()


def test_imitation_table1_quick_plan_passes_auto_precision_to_bc_only():
    spec, trials = reproduce.plan("imitation/table1", "quick")
    by_preset = {}
    for trial in trials:
        by_preset.setdefault(trial["preset"], []).append(trial)
    for task in ("cartpole_swingup", "walker_walk", "reacher_easy"):  # all three of the study's columns
        assert len(by_preset[f"imitation/{task}-knn-quick"]) == 2 * 2 * 3 * 3  # metric x weighting x 3 SSL x seeds
        assert len(by_preset[f"imitation/{task}-bc-quick"]) == 3 * 3
        assert all("precision=auto" in t["overrides"] for t in by_preset[f"imitation/{task}-abc-crop-quick"])
        (expert,) = by_preset[f"imitation/{task}-expert-quick"]
        # the state expert's compiled update refuses bf16 (which auto may choose)
        assert not any(o.startswith("precision=") for o in expert["overrides"])
    walker_bc = by_preset["imitation/walker_walk-bc-quick"][0]["overrides"]  # a task reads its own stages
    assert any(o.startswith("imitate.dataset=") and "expert-walker_walk" in o for o in walker_bc), walker_bc
    _, single = reproduce.plan("imitation/table1-reacher_easy", "quick")
    # its trials are the one task's (pretraining runs are no sweep trials)
    assert {t["preset"].split("/")[1].split("-")[0] for t in single} == {"reacher_easy"}


def test_the_imitation_column_at_the_studys_control_rate_runs_every_stage_at_action_repeat_1():
    """``imitation/table1-<task>-ar1`` (issue 31): the quick presets at action repeat 1, expert included
    (each config valid as the stage would build it); the quick column itself stays at the PlaNet rate."""
    from visrep import config
    from visrep.commands.studies import STUDIES

    stages = STUDIES["imitation/table1-cartpole_swingup-ar1"]["quick"]["stages"]
    for st in stages:
        if st["kind"] == "pretrain":  # reads the expert's frames: no env of its own
            assert not any(o.startswith("env.") for o in st["overrides"])
            continue
        for preset in st["presets"]:
            overrides = [o for o in st["overrides"] if "{" not in o and "," not in o]
            assert config.load(preset, overrides).env.action_repeat == 1, (st["name"], preset)
    (expert,) = [st for st in stages if st["kind"] == "expert"]
    cfg = config.load(expert["presets"][0], expert["overrides"])
    assert (cfg.frames, cfg.expert.episodes) == (100_000, 10)
    assert cfg.expert.min_return is None  # cartpole's return is graded: every demo kept
    plain = STUDIES["imitation/table1-cartpole_swingup"]["quick"]["stages"]
    assert config.load(plain[0]["presets"][0], plain[0]["overrides"]).env.action_repeat == 8
    # reacher_easy's is all or nothing: the demos keep only episodes that reach the target
    reacher = STUDIES["imitation/table1-reacher_easy-ar1"]["quick"]["stages"][0]
    assert config.load(reacher["presets"][0], reacher["overrides"]).expert.min_return == 500


def test_an_unfinished_expert_stage_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    """A stopped reproduce leaves its expert stage's run with a checkpoint and no demos: the re-run continues
    that run (``visrep expert --resume``), as it continues an unfinished pretraining, instead of starting over."""
    import json

    item = {"about": "fake expert stage", "report": [],
            "quick": {"stages": [studies.stage("expert", "expert", ["imitation/fake-expert-debug"])]}}
    monkeypatch.setitem(reproduce.STUDIES, "test/expert", item)
    out = tmp_path / "out"
    # what a stop at 200 of 300 frames leaves: the stage's run dir, a checkpoint, no demos
    assert cli.main(["train", "imitation/fake-expert-debug", f"runs_dir={out / 'expert'}", "frames=200",
                     "checkpoint_every_frames=100"]) == 0
    (part,) = [q.parent for q in (out / "expert").rglob("config.yaml")]
    saved = part / "config.yaml"  # the stopped run's own budget is the stage's 300 frames
    saved.write_text(saved.read_text().replace("frames: 200\n", "frames: 300\n"))
    calls = []
    real = reproduce.call
    monkeypatch.setattr(reproduce, "call", lambda argv, *a: calls.append(argv) or real(argv, *a))
    assert cli.main(["reproduce", "test/expert", "--out", str(out)]) == 0
    assert calls == [["expert", "--resume", str(part)]]
    card = json.loads((part / "demos" / "card.json").read_text())
    assert card["expert"]["run_dir"] == str(part) and card["expert"]["frames_trained"] == 300
    assert [q.parent for q in (out / "expert").rglob("config.yaml")] == [part]  # no second run


def test_staged_item_runs_end_to_end_then_a_rerun_runs_nothing(tmp_path, monkeypatch, capsys):
    """First with ``--only``: the BC stage runs the one trial its glob picks, the kNN stage (no match) is
    passed over, the report waits; then the plain run does the rest and reports; then a re-run runs nothing."""
    import json

    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(reproduce.STUDIES, "test/staged", staged_item(tmp_path / "cache"))
    out = tmp_path / "out"
    assert cli.main(["reproduce", "test/staged", "--out", str(out), "--only", "*byol*"]) == 0
    assert "--only ran part of test/staged" in capsys.readouterr().err
    status = {("byol" in t["id"]): t["status"] for t in json.loads((out / "bc" / "sweep.json").read_text())["trials"]}
    assert status[True] == "finished" and status.get(False) != "finished", status
    assert not (out / "knn").exists() and not (out / "report").exists()
    assert cli.main(["reproduce", "test/staged", "--out", str(out)]) == 0
    (expert,) = [p.parent.parent for p in (out / "expert").rglob("card.json")]
    encoders = sorted(str(p.parent) for p in (out / "pretrain").rglob("pretrain.json"))
    assert len(encoders) == 2
    bc = json.loads((out / "bc" / "sweep.json").read_text())["trials"]
    assert sorted(o for t in bc for o in t["overrides"] if o.startswith("encoder.checkpoint=")) == [
        f"encoder.checkpoint={e}" for e in encoders]
    assert all(f"imitate.dataset={expert}" in t["overrides"] and t["status"] == "finished" for t in bc)
    table = (out / "report" / "imitation_table.md").read_text()
    assert "BYOL" in table and "SIMCLR" in table
    before = run_files(out)
    capsys.readouterr()

    assert cli.main(["reproduce", "test/staged", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert run_files(out) == before  # no stage ran again: no new run dir
    assert json.loads((out / "bc" / "sweep.json").read_text())["trials"] == bc
    assert err.count("skipped") == 5, err  # expert, two pretrainings, two sweeps


def test_the_mechanism_item_keeps_its_replays_so_extend_can_resume_finished_arms(tmp_path, capsys):
    """issue 29: the arms still rising at 30k frames go on to 60k with ``--extend 60000``; the sweep keeps
    each finished trial's replay for it, and the flag reaches the sweep."""
    assert cli.main(["reproduce", "aic/mechanism-cartpole", "--dry-run", "--extend", "60000",
                     "--out", str(tmp_path / "m")]) == 0
    (line,) = [x for x in capsys.readouterr().err.splitlines() if x.startswith("will run: visrep sweep")]
    assert line.endswith("--extend 60000 --keep-replay"), line


def test_an_only_glob_that_matches_no_trial_is_refused_before_anything_runs(tmp_path, capsys):
    assert cli.main(["reproduce", "debug/augment", "--out", str(tmp_path / "aug"), "--only", "nope*", "--dry-run"]) == 2
    assert "matches no trial" in capsys.readouterr().err
    assert cli.main(["reproduce", "debug/augment", "--out", str(tmp_path / "aug"), "--only", "nope*"]) == 2
    assert "--only 'nope*' matches no trial of this item" in capsys.readouterr().err
    assert not (tmp_path / "aug").exists()


def test_a_failed_stage_is_refused_in_one_line_on_the_rerun(tmp_path, monkeypatch, capsys):
    item = staged_item(tmp_path / "cache", pretrain_extra="/nowhere")  # a dataset path that does not exist
    item["quick"]["stages"] = item["quick"]["stages"][:2]
    monkeypatch.setitem(reproduce.STUDIES, "test/staged", item)
    out = tmp_path / "out"
    assert cli.main(["reproduce", "test/staged", "--out", str(out)]) == 1
    assert "stage 'pretrain' failed" in capsys.readouterr().err
    before = run_files(out)
    assert cli.main(["reproduce", "test/staged", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "stage 'pretrain' failed on an earlier run" in err[0] and "--retry-failed" in err[0], err
    assert run_files(out) == before  # nothing ran: not the expert, not the failed stage


def test_walker_divergence_ablations_change_one_thing_each_and_report_apart():
    # issue 12: every stage is the diverging command with one change (the keys it names), under its own run name
    spec = studies.STUDIES["dmc/walker-drq-divergence"]["quick"]
    stages = {st["name"]: st for st in spec["stages"]}
    base = dict(item.split("=", 1) for item in stages["baseline"]["overrides"])
    assert base["agent.batch_size"] == "128" and base["agent.k_target"] == base["agent.m_q"] == "1"
    names = set()
    for name, st in stages.items():
        items = dict(item.split("=", 1) for item in st["overrides"])
        names.add(items.pop("run_name"))
        if name in ("baseline", "drq-paper"):
            continue
        changed = {k for k in set(base) | set(items) if base.get(k) != items.get(k)} - {"run_name"}
        assert changed and changed <= {"agent.encoder_tau", "agent.k_target", "agent.m_q", "agent.batch_size",
                                       "agent.alpha_beta1", "env.render", "agent.critic_lr", "agent.actor_lr",
                                       "agent.actor_update_every", "agent.critic_target_update_every",
                                       "agent.critic_tau"}, (name, changed)
        assert all(items[k] != base.get(k) for k in changed if k in items), name
    assert len(names) == len(stages)  # one experiment per stage, never merged in the report
    assert stages["encoder-tau"]["overrides"][-1] == "agent.encoder_tau=0.01"


def test_the_carracing_tuned_item_collects_along_a_raw_pixel_run_and_spaces_stacks_by_its_frame_skip():
    """Sec. 5.2's setting (buffer 2000, frame skip 6) for every PPO arm; the pretraining frames come from the
    checkpoints of a Raw-Pixel PPO run at that frame skip, and the pretraining stacks follow the dataset's
    frame skip (spacing / offset 0) instead of a fixed 8."""
    from visrep import config
    from visrep.commands import studies

    spec = studies.STUDIES["carracing/table-tuned"]["quick"]
    names = [st["name"] for st in spec["stages"]]
    assert names[:2] == ["ppo-collect", "collect"]
    assert "collect.policy={ppo-collect}/seed1" in spec["stages"][1]["overrides"]
    assert "keep_checkpoints=10" in spec["stages"][0]["overrides"]
    for arm in ("raw", "random-cnn", "vae", "vae-frameskip", "infomax", "infomax-action"):
        cfg = config.load(f"carracing/ppo-{arm}-tuned")
        assert (cfg.env.frame_skip, cfg.agent.rollout_steps) == (6, 2000)
    assert config.load("carracing/collect-ppo-tuned").env.frame_skip == 6
    for objective in ("vae-frameskip", "infomax", "infomax-action"):
        p = config.load(f"carracing/pretrain-{objective}-tuned").pretrain
        assert p.spacing == 0 and p.offset == 0  # the dataset's frame skip: 6 here, 8 for Sec. 5.1's data
