"""The import rules of docs/ARCHITECTURE.md, checked by parsing every module's imports."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "visrep"
RULES = {
    "envs": ("torch", "visrep.agents", "visrep.objectives"),
    "encoders": ("visrep.envs", "visrep.agents", "visrep.objectives", "visrep.log"),
    "augment.py": ("visrep.envs", "visrep.agents", "visrep.objectives", "visrep.log", "visrep.accel"),
    "accel": ("visrep.agents", "visrep.objectives", "visrep.envs", "visrep.train", "visrep.data"),
    "objectives": ("visrep.agents", "visrep.data", "visrep.envs", "visrep.log"),
    "agents": ("visrep.envs", "visrep.data", "visrep.log"),
    "data": ("visrep.agents", "visrep.objectives"),
}


def imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("room", sorted(RULES))
def test_room_import_rules(room):
    files = [SRC / room] if room.endswith(".py") else sorted((SRC / room).rglob("*.py"))
    assert files, room
    for path in files:
        for name in imported_modules(path):
            for banned in RULES[room]:
                assert not (name == banned or name.startswith(banned + ".")), \
                    f"{path.relative_to(SRC)} imports {name}, which room '{room}' must not import"


def test_importing_visrep_imports_no_simulator():
    code = ("import sys, visrep, visrep.cli, visrep.config, visrep.registry, visrep.envs; "
            "print(','.join(m for m in ('dm_control', 'mujoco', 'Box2D', 'vizdoom') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
