import json

from visrep.bench import throughput
from visrep.cli import main


def test_throughput_bench_reports_every_key_on_a_tiny_setting():
    result = throughput.run(batch_size=8, repeats=1, render=False)
    for key in ("replay_bytes_per_transition", "naive_bytes_per_transition", "updates_per_s_fp32",
                "updates_per_s_fast", "batch_size", "encoder", "update_gflops_fast", "matmul_peak_gflops_bf16"):
        assert key in result, key
    assert result["replay_bytes_per_transition"] <= 1.2 * result["frame_bytes"]
    assert result["naive_bytes_per_transition"] >= 6 * result["frame_bytes"]
    assert result["update_gflop"] > 0
    rounds = result["updates_per_s_fast_rounds"]  # the best round is the one reported, timed after a peak round
    assert len(rounds) == len(result["matmul_gflops_bf16_rounds"]) == 5
    assert max(rounds) == result["updates_per_s_fast"]


def test_doctor_json(capsys):
    main(["doctor", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert {"MUJOCO_GL", "torch_threads", "native_kernels", "suites"} <= set(report)
    assert any(s.get("suite") == "fake" and s.get("ok") for s in report["suites"])


def test_allocator_setting_applies_once_and_can_be_opted_out():
    import subprocess
    import sys

    code = ("from visrep.allocator import tune_malloc, malloc_tuned; "
            "print(malloc_tuned(), tune_malloc(), malloc_tuned())")
    tuned = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert tuned == ["False", "True", "True"]  # glibc Linux: mallopt accepted
    env = {**__import__("os").environ, "VISREP_MALLOC": "default"}
    opted = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert opted.stdout.split() == ["False", "False", "False"]
