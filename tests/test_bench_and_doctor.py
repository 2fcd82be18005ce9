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


def test_doctor_json(capsys):
    main(["doctor", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert {"MUJOCO_GL", "torch_threads", "suites"} <= set(report)
    assert any(s.get("suite") == "fake" and s.get("ok") for s in report["suites"])
