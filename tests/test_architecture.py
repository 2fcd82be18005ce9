"""The import rules of docs/ARCHITECTURE.md, checked by parsing every module's imports."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "visrep"
RULES = {  # docs/ARCHITECTURE.md's "must not import" column
    "errors.py": ("visrep",),
    "config.py": ("visrep.agents", "visrep.envs"),
    "envs": ("torch", "visrep.agents", "visrep.objectives"),
    "encoders": ("visrep.envs", "visrep.agents", "visrep.objectives", "visrep.log"),
    "augment.py": ("visrep.envs", "visrep.agents", "visrep.objectives", "visrep.log", "visrep.accel"),
    "views.py": ("visrep.agents", "visrep.envs", "visrep.augment"),  # augment imports views, not back
    "ops.py": ("visrep.agents", "visrep.envs"),
    "optim.py": ("visrep.agents", "visrep.envs"),
    "oscillation.py": ("visrep.agents", "visrep.analysis", "visrep.train"),
    "accel": ("visrep.agents", "visrep.objectives", "visrep.envs", "visrep.train", "visrep.data"),
    "objectives": ("visrep.agents", "visrep.data", "visrep.envs", "visrep.log"),
    "agents": ("visrep.envs", "visrep.data", "visrep.log", "visrep.analysis", "visrep.train", "visrep.oscillation"),
    "taps.py": ("visrep",),
    "step.py": ("visrep.agents", "visrep.objectives", "visrep.train", "visrep.analysis", "visrep.envs", "visrep.data",
                "visrep.log"),  # the one guarded step, shared by agents and objectives
    "analysis": ("visrep.train", "visrep.commands"),  # analyses read results; rebuilding a run is train/'s
    "train": ("visrep.commands",),
    "sweep.py": ("visrep.commands",),
    "api.py": ("visrep.commands",),
    "imitation": ("visrep.envs", "visrep.log"),
    "data": ("visrep.agents", "visrep.objectives"),
    "log.py": ("visrep.agents",),
    "checkpoint.py": ("visrep.agents",),
    "rundir.py": ("visrep.agents",),
    "utils.py": ("visrep.agents",),
    "allocator.py": ("visrep.agents",),
}


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports, in each form: ``import a.b``, ``from a import b`` (both ``a`` and
    ``a.b``: ``from visrep import log`` imports ``visrep.log``) and relative imports, resolved."""
    package = ".".join(("visrep", *path.relative_to(SRC).parent.parts))
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, *([base] if base else [])])
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


def test_the_import_scanner_sees_every_form(tmp_path):
    fake = SRC / "agents" / "_scanner_probe.py"
    text = "import visrep.envs.dmc\nfrom visrep import log\nfrom ..analysis import stats\nfrom . import sac\n"
    fake.write_text(text)
    try:
        found = imported_modules(fake)
    finally:
        fake.unlink()
    assert {"visrep.envs.dmc", "visrep.log", "visrep.analysis.stats", "visrep.agents.sac"} <= found


def test_no_agent_imports_sac_or_ppo():
    """Shared pieces live in rooms of their own (agents/augmentation.py, diagnostics.py, step.py, networks.py,
    targets.py, aic_representation.py): no agent module imports SAC's or PPO's (issue 32). AIC on DQN is built
    on DQN by name (its config, head and target) and imports agents/dqn.py."""
    agents = {"sac", "ppo"}
    for path in sorted((SRC / "agents").glob("*.py")):
        for name in imported_modules(path):
            other = name.removeprefix("visrep.agents.").split(".")[0] if name.startswith("visrep.agents.") else ""
            assert not (other in agents and other != path.stem), f"agents/{path.name} imports agents/{other}.py"


@pytest.mark.parametrize("room", sorted(RULES))
def test_room_import_rules(room):
    files = [SRC / room] if room.endswith(".py") else sorted((SRC / room).rglob("*.py"))
    assert files, room
    for path in files:
        for name in imported_modules(path):
            for banned in RULES[room]:
                if room == "errors.py" and name == "visrep":  # only "from visrep import X" would break it
                    continue
                assert not (name == banned or name.startswith(banned + ".")), \
                    f"{path.relative_to(SRC)} imports {name}, which room '{room}' must not import"


def test_importing_visrep_imports_no_simulator():
    code = ("import sys, visrep, visrep.cli, visrep.config, visrep.registry, visrep.envs; "
            "print(','.join(m for m in ('dm_control', 'mujoco', 'Box2D', 'vizdoom') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
