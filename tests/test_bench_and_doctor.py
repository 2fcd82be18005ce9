import json

import torch

from visrep.bench import throughput
from visrep.cli import main


def test_throughput_bench_reports_every_key_on_a_tiny_setting():
    result = throughput.run(batch_size=8, repeats=1, render=False, peak_seconds=0.2)
    for key in ("replay_bytes_per_transition", "naive_bytes_per_transition", "updates_per_s_fp32",
                "updates_per_s_fast", "batch_size", "encoder", "update_gflops_fast", "matmul_peak_gflops_bf16"):
        assert key in result, key
    assert result["replay_bytes_per_transition"] <= 1.2 * result["frame_bytes"]
    assert result["naive_bytes_per_transition"] >= 6 * result["frame_bytes"]
    assert result["update_gflop"] > 0
    rounds = result["updates_per_s_fast_rounds"]  # the best round is the one reported, timed after a peak round
    assert len(rounds) == len(result["matmul_gflops_bf16_rounds"]) == 5
    assert max(rounds) == result["updates_per_s_fast"]


def test_the_update_profile_counts_the_encoders_flops_by_hand_and_splits_the_whole_update():
    """DrQ's encoder at 9x84x84: 3x3 convs, 32 filters, stride 2 then 1 -> maps 41, 39, 37, 35; each output
    value costs in_channels x 9 multiply-adds. The profile's parts add up to the profiled update."""
    hand = [2.0 * 32 * side**2 * cin * 9 for side, cin in ((41, 9), (39, 32), (37, 32), (35, 32))]
    assert throughput.conv_layers_flops() == hand
    result = throughput.profile_update("fp32", False, batch_size=4, repeats=1)
    parts = result["parts"]
    assert set(parts) == {name for name, _ in throughput.PROFILE_PARTS} | {"other"}
    assert abs(sum(p["ms_per_update"] for p in parts.values()) - result["profiled_ms_per_update"]) < 1e-6
    assert abs(sum(p["share"] for p in parts.values()) - 1) < 1e-9
    assert parts["conv forward"]["ms_per_update"] > 0 and parts["conv backward"]["ms_per_update"] > 0
    assert result["conv_gflop_per_image_forward"] == sum(hand) / 1e9 and len(result["top_ops"]) == 10
    if "conv_forward_passes_per_update" in result:  # where the kernels are named per layer call
        # online s, online s' (the actor's next action) and the target's s': the actor reuses s's features
        assert result["conv_forward_passes_per_update"] == 3 and result["conv_backward_passes_per_update"] == 1


def test_bench_throughput_profile_flag_reaches_the_bench(monkeypatch, capsys):
    from visrep.commands import bench

    seen = {}
    monkeypatch.setitem(bench.BENCHES, "throughput", lambda *args, **kw: seen.update(args=args, kw=kw) or {"ok": 1})
    assert main(["bench", "throughput", "--json", "--profile", "--batch-size", "128", "--no-render"]) == 0
    assert seen == {"args": (128, 5, False), "kw": {"profile": True}} and json.loads(capsys.readouterr().out)


def test_the_benches_batch_is_consecutive_frames_of_the_asked_widths():
    from visrep.bench.common import pixel_batch

    batch = pixel_batch(5, (9, 8, 8), action_dim=6)
    assert batch.obs.shape == (5, 9, 8, 8) and batch.obs.dtype == torch.uint8 and batch.action.shape == (5, 6)
    assert torch.equal(batch.next_obs[:-1], batch.obs[1:])  # s' of row i is s of row i + 1
    assert batch.action.abs().max() <= 1 and torch.equal(pixel_batch(5, (9, 8, 8), 6).obs, batch.obs)


def test_svea_bench_reports_every_rate_and_ratio_on_a_tiny_setting():
    from visrep.bench import svea

    result = svea.run(batch_size=4, repeats=1, rounds=1)
    for key in ("rad_updates_per_s", "svea_updates_per_s", "svea_torch_conv_updates_per_s",
                "random_conv_per_s_native", "random_conv_per_s_torch"):
        assert result[key] > 0, key
    assert result["svea_over_rad_time"] == result["rad_updates_per_s"] / result["svea_updates_per_s"]
    assert result["random_conv_speedup_native"] > 0 and "native_kernels" in result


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


def test_a_failed_native_build_shows_its_compiler_output_in_doctor(monkeypatch, tmp_path, capsys):
    from pathlib import Path

    from visrep.accel import native

    cc = tmp_path / "broken-cc"
    cc.write_text("#!/bin/sh\necho 'shift.c:1:1: warning: first' >&2\n"
                  "echo 'shift.c:2:1: error: no AMX today' >&2\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # nothing cached: this cc must build
    monkeypatch.setattr("visrep.envs.doctor.check_suites", lambda: [])  # the kernels line only
    native.library.cache_clear()
    native.amx_conv_available.cache_clear()
    try:
        assert native.library() is None
        line = native.status()
        assert line.startswith("build failed (shift.c:2:1: error: no AMX today); full compiler output: "), line
        log = Path(line.split("full compiler output: ")[1].split(" -- ")[0])
        assert log.read_text().count("error: no AMX today") == len(native.FLAG_SETS)  # every attempt kept
        main(["doctor", "--json"])
        assert json.loads(capsys.readouterr().out)["native_kernels"] == line
    finally:
        native.library.cache_clear()
        native.amx_conv_available.cache_clear()


def test_bench_heavy_times_a_preset_path_on_its_probed_setting_beside_plain_fp32():
    """``visrep bench heavy``: the quarter-width ResNet-18 SAC update of its quick preset, built from the
    preset without an env, timed on the setting a run would pick and on plain fp32, with GFLOP/s and its
    share of the matmul peak (best and median of the rounds timed between)."""
    from visrep.bench.heavy import run

    result = run(repeats=1, rounds=1, only=("sac_resnet18_quarter",))
    row = result["paths"]["sac_resnet18_quarter"]
    assert row["preset"] == "aic/cartpole_swingup-sac-resnet18-quick" and row["gflop_per_step"] > 0.1
    assert row["steps_per_s_probed"] > 0 and row["steps_per_s_plain_fp32"] > 0
    dtype = row["dtype_probed"]
    assert 0 < row[f"fraction_of_{dtype}_peak_probed"] <= row[f"fraction_of_{dtype}_median_peak_probed"]
    assert result["matmul_peak_gflops_fp32_best"] >= result["matmul_peak_gflops_fp32_median"] > 0
