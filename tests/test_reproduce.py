"""visrep reproduce: every study item's plan builds at both scales; the plan and its cost are listed first."""

import pytest
import yaml

from visrep import cli
from visrep.commands import reproduce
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
