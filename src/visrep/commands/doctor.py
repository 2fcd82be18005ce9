"""``visrep doctor``: render one frame of each installed suite; report backend, threads and bf16."""

from __future__ import annotations

import argparse
import os


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def main(args: argparse.Namespace) -> int:
    import torch

    from visrep import accel
    from visrep.envs.doctor import check_suites
    from visrep.utils import resolve_precision

    report = {
        "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cuda": torch.cuda.is_available(),
        "bf16_matmul_speedup": accel.bf16_speedup("cpu", 1024),
        "precision_auto": resolve_precision("auto", "cpu"),  # what precision=auto (the quick preset) runs here
        "native_kernels": accel.status(),  # a failed build: its first error and the log path
        "carla_server": carla_server_status(),  # reachable? (VISREP_CARLA_HOST / VISREP_CARLA_PORT)
        "suites": check_suites(),
    }
    if args.json:
        import json

        print(json.dumps(report, indent=2, default=str))
        return 0
    for key, value in report.items():
        if key != "suites":
            print(f"{key:>22}: {value}")
    for suite in report["suites"]:
        status = "ok  " if suite.get("ok") else "FAIL"
        print(f"  [{status}] {suite.get('suite')}: {suite.get('detail')}")
    return 0 if all(s.get("ok") or s.get("optional") for s in report["suites"]) else 1


def carla_server_status() -> dict:
    from visrep.envs.carla import server_status

    return server_status(os.environ.get("VISREP_CARLA_HOST", "localhost"),
                         int(os.environ.get("VISREP_CARLA_PORT", "2000")))
