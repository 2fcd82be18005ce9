"""Paradigm dispatch: run a config's paradigm (a row of ``registry.PARADIGMS``) in a run dir.

The one entry every caller uses (``visrep train``, ``visrep sweep``'s trials, ``visrep expert``, the
Python API ``visrep.train``), so the CLI holds argument parsing only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def run(cfg: Any, run_dir: Path, resume: bool = False) -> dict:
    """Run ``cfg``'s paradigm in ``run_dir`` (``resume``: from its newest good checkpoint); returns the
    loop's result (``stopped``, ``frame``, ``eval``)."""
    from visrep import registry

    registry.check_agent(cfg.paradigm, cfg.agent.name)
    return registry.resolve(registry.paradigm(cfg.paradigm).run)(cfg, run_dir, resume=resume)
