"""Helper of tests/test_sweep_faults.py (slow): a Ray sweep on a local multi-node cluster loses a node mid-trial.

``python tests/ray_node_loss.py OUT`` runs a straight local sweep of two debug trials, then the same grid
on a cluster of a CPU-less head and two one-CPU raylets on this machine; once both trials have checkpointed,
one raylet is killed. Prints one JSON line: whether every trial finished with the straight run's eval.csv.
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

out = Path(sys.argv[1])
TINY = ["frames=1500", "checkpoint_every_frames=250", "eval_every_frames=250", "log_every_frames=250",
        "tensorboard=false", "torch_threads=1"]
env = {**os.environ, "MUJOCO_GL": "egl"}


def sweep(where, *extra):
    return [sys.executable, "-m", "visrep.cli", "sweep", "debug", "--seeds", "1-2", *TINY, "--out", str(where),
            "--poll", "0.2", *extra]


subprocess.run(sweep(out / "straight", "--workers", "2", "--retries", "0"), check=True, env=env,
               capture_output=True)

from ray.cluster_utils import Cluster  # noqa: E402

cluster = Cluster(initialize_head=True, connect=False, head_node_args={"num_cpus": 0, "include_dashboard": False})
nodes = [cluster.add_node(num_cpus=1) for _ in range(2)]
cluster.wait_for_nodes()
faulty = out / "ray"
proc = subprocess.Popen(sweep(faulty, "--backend", "ray", "--address", cluster.address, "--retries", "2"),
                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
killed = False
try:
    deadline = time.time() + 600
    while proc.poll() is None:
        assert time.time() < deadline, "the Ray sweep ran past 600 s"
        runs = [faulty / "debug" / f"seed{s}" for s in (1, 2)]
        steps = [sorted((r / "checkpoints").glob("step_*.pt")) for r in runs]
        unfinished = [not (r / "eval.csv").is_file() or "1500," not in (r / "eval.csv").read_text() for r in runs]
        if not killed and all(steps) and all(unfinished):
            cluster.remove_node(nodes[1], allow_graceful=False)  # its trial dies mid-run, between checkpoints
            killed = True
        time.sleep(0.05)
    stderr = proc.stderr.read()
finally:
    if proc.poll() is None:
        proc.kill()
    cluster.shutdown()

trials = json.loads((faulty / "sweep.json").read_text())["trials"]
same = {t["id"]: (faulty / t["id"] / "eval.csv").read_text() == (out / "straight" / t["id"] / "eval.csv").read_text()
        for t in trials}
print(stderr[-1500:], file=sys.stderr)
print(json.dumps({"node_killed": killed, "exit_code": proc.returncode,
                  "statuses": {t["id"]: t["status"] for t in trials},
                  "attempts": {t["id"]: t.get("attempts", 0) for t in trials},
                  "causes": {t["id"]: [h["cause"] for h in t.get("history", []) if h["cause"]] for t in trials},
                  "eval_csv_identical": same, "all_identical": all(same.values())}))
