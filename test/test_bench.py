"""The benchmark's bookkeeping (not its timings): passes, order, the median pass per case."""
from __future__ import annotations

import pytest

from tartanvo_ros import bench


def test_passes_alternate_the_order_of_the_cases(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    monkeypatch.setattr(bench, "run_isolated", lambda c, *a: calls.append(c) or {"case": c, "ms_median": 1.0})
    passes = bench.run_rounds(["a", "b", "c"], 3, 10, "cpu", 0)
    assert calls == ["a", "b", "c", "c", "b", "a", "a", "b", "c"]
    assert [[r["case"] for r in p] for p in passes] == [["a", "b", "c"], ["c", "b", "a"], ["a", "b", "c"]]


@pytest.mark.parametrize("medians, chosen", [([30.0, 10.0, 20.0], 20.0), ([40.0, 10.0], 10.0), ([5.0], 5.0)])
def test_the_table_takes_the_median_pass_with_all_pass_medians(medians: list, chosen: float) -> None:
    runs = [{"case": "x", "ms_median": m, "ms_p90": m + 1} for m in medians]
    out = bench.median_round(runs)
    assert out["ms_median"] == chosen and out["ms_p90"] == chosen + 1
    assert out["ms_median_rounds"] == medians


def test_lockstep_times_both_sides_in_turn_and_returns_a_table_row() -> None:
    """Two real processes (the published architecture, random weights): the protocol ends and every pair is timed."""
    row = bench.run_isolated("official-lockstep", 2, "cpu", 2)
    assert row["case"] == "official-lockstep" and len(row["ms"]) == len(row["plain_ms"]) == 2
    assert row["ratio"] == pytest.approx(row["plain_ms_median"] / row["ms_median"])
    # Winograd convolutions execute about a third of the architecture's direct-convolution arithmetic.
    assert row["gflop_direct_per_pair"] > 100 and 20 < row["gflop_per_pair"] < 0.5 * row["gflop_direct_per_pair"]
    assert row["peak_rss_mb"] > 0
    assert len(row["conv_gflops_around"]) == 2 and min(row["conv_gflops_around"]) > 0  # the peak of the same minutes


def test_the_peak_is_the_larger_of_the_theoretical_and_the_measured_rates() -> None:
    assert bench.fp32_peak_gflops(269.0, [225.0, 240.0]) == 269.0
    assert bench.fp32_peak_gflops(269.0, [300.0, 332.0]) == 332.0  # a GEMM above it: the clock is higher than reported


def test_pipelined_throughput_is_wall_time_over_frames(monkeypatch: pytest.MonkeyPatch) -> None:
    """One figure for the whole stream, not intervals between results (they come in bursts)."""
    import time

    def fake_pipelined(session, items):
        for tag, *_ in items:
            time.sleep(0.002)
            yield tag, None

    monkeypatch.setattr(bench, "pipelined", fake_pipelined)
    times = bench._time_pipelined(None, [None] * 20, None)
    assert len(times) == 1 and 2.0 <= times[0] < 10.0


def test_table_marks_throughput_rows_and_gpu_rows() -> None:
    rows = [{"case": "default-pipeline-pipelined", "device": "cpu", "threads": 1, "ms_median": 25.0, "ms_p90": None,
             "fps": 40.0, "peak_rss_mb": 400.0},
            {"case": "official-optimised", "device": "cuda", "threads": 2, "ms_median": 40.0, "ms_p90": 41.0, "fps": 25.0,
             "peak_rss_mb": 900.0, "peak_cuda_mb": 1200.0, "gflop_per_pair": 40.0, "gflop_direct_per_pair": 104.7}]
    rows[1]["host_steal_pct"] = 12.34
    # 104.7 GFLOP of direct-convolution arithmetic in 0.5 s: 209.4 GFLOP/s, 78 % of 269, 60 % of the faster rate around it
    rows.append({"case": "official-optimised", "device": "cpu", "threads": 2, "ms_median": 500.0, "ms_p90": 510.0,
                 "fps": 2.0, "peak_rss_mb": 1000.0, "gflop_per_pair": 40.0, "gflop_direct_per_pair": 104.7,
                 "conv_gflops_around": [300.0, 349.0], "host_steal_pct": 0.0})
    table = bench.format_table(rows, 269.0, 225.0).splitlines()
    assert "| 25.0 | - | 40.0 |" in table[2]
    assert "n/a (GPU)" in table[3] and "900 (GPU 1200)" in table[3]
    assert table[0].endswith("| host steal % |") and table[2].endswith("| 400 | - |") and table[3].endswith("| 12.3 |")
    assert table[4].endswith("| 78 | 60 (of 349) | 1000 | 0.0 |")
    assert all(line.count("|") == table[0].count("|") for line in table)


def test_a_timed_case_records_the_hosts_steal_its_peak_rss_and_the_convolution_rate_after_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from tartanvo_ros.cpuinfo import CpuTimes

    events: list = []
    samples = iter([CpuTimes(busy=100, steal=10), CpuTimes(busy=190, steal=40)])
    monkeypatch.setattr(bench, "cpu_times", lambda: next(samples))
    monkeypatch.setattr(bench, "measured_conv_gflops", lambda threads: events.append(("conv", threads)) or 320.0)
    monkeypatch.setattr(bench, "_peak_rss_mb", lambda: events.append("rss") or 500.0)
    result: dict = {}
    times = bench._timed_on_host(result, lambda: events.append("case") or [1.0, 2.0], conv_before=300.0, conv_threads=2)
    assert times == [1.0, 2.0]
    assert events == ["case", "rss", ("conv", 2)]  # the peak RSS before the second convolution's buffers
    assert result == {"host_steal_pct": 25.0, "peak_rss_mb": 500.0, "conv_gflops_around": [300.0, 320.0]}
    samples = iter([CpuTimes(busy=100, steal=10), CpuTimes(busy=190, steal=40)])
    plain: dict = {}
    bench._timed_on_host(plain, lambda: [1.0])  # no rate before (a GPU case, the default pipeline): none after
    assert "conv_gflops_around" not in plain and plain["host_steal_pct"] == 25.0


def test_a_cpu_case_of_the_published_network_measures_the_convolution_rate_first_and_last(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """In its own process the rate is taken before the model exists (its buffers stay below the case's peak RSS)."""
    events: list = []
    monkeypatch.setattr(bench, "measured_conv_gflops", lambda threads: events.append("conv") or 300.0 + len(events))
    real_step = bench._official_step

    def step_spy(*args: object) -> object:
        events.append("model")
        return real_step(*args)

    monkeypatch.setattr(bench, "_official_step", step_spy)
    monkeypatch.setattr(bench, "_setup_process", lambda *a: None)  # keep this process's thread and allocator settings
    row = bench.run_case("pose-only", 2, "cpu", 1)
    assert events[:2] == ["conv", "model"] and events[-1] == "conv" and events.count("conv") == 2
    assert row["conv_gflops_around"] == [301.0, 303.0] and row["peak_rss_mb"] > 0
    assert "conv_gflops_around" not in bench.run_case("default-pipeline", 2, "cpu", 1)


@pytest.mark.parametrize("name, options", [
    ("default-pipeline", set()),
    ("default-pipeline-pipelined-balanced", {"pipelined", "balanced"}),
    ("default-pipeline-balanced-torch", {"balanced", "torch"}),
    ("default-pipeline-pipelined-balanced-torch", {"pipelined", "balanced", "torch"}),
    ("default-pipeline-network", {"network"}),
])
def test_default_pipeline_case_suffixes_combine_in_any_order(name: str, options: set) -> None:
    assert bench.default_pipeline_options(name) == options


@pytest.mark.parametrize("name", ["default-pipeline-fast", "default-pipeline-lean", "default-pipeline-balanced-balanced", "default-pipelinebalanced",
                                  "default-pipeline-"])
def test_an_unknown_default_pipeline_suffix_is_refused(name: str) -> None:
    with pytest.raises(ValueError, match="unknown case"):
        bench.default_pipeline_options(name)


@pytest.mark.parametrize("case, preset, backend", [("default-pipeline-balanced-torch", "balanced", "torch"),
                                                   ("default-pipeline", "balanced-lean", None)])
def test_default_pipeline_cases_run_the_bundled_model_with_the_preset_their_suffix_names(
    monkeypatch: pytest.MonkeyPatch, case: str, preset: str, backend: "str | None"
) -> None:
    """Few frames, real pipeline: the row records the DIS preset and the backend the session actually ran."""
    monkeypatch.setattr(bench, "_setup_process", lambda *a: None)  # keep this process's thread settings
    row = bench.run_case(case, 1, "cpu", 1)
    assert row["dis_preset"] == preset and row["case"] == case and len(row["ms"]) == 1
    if backend is not None:
        assert row["inference_backend"] == backend


def test_the_conv_peak_is_a_rate_of_the_convolutions_arithmetic(monkeypatch: pytest.MonkeyPatch) -> None:
    """2 * Cin * Cout * 9 * H * W FLOPs over the best time of a real convolution of that shape."""
    import torch

    monkeypatch.setattr(bench, "CONV_PEAK_SHAPE", (4, 3, 8, 6))
    seen = {}

    def best(op, flop, repeats):
        seen["flop"], seen["out"] = flop, op()
        return 1.0

    monkeypatch.setattr(bench, "_best_gflops", best)
    threads = torch.get_num_threads()
    try:
        assert bench.measured_conv_gflops(threads=1, repeats=2) == 1.0
    finally:
        torch.set_num_threads(threads)
    assert seen["flop"] == 2 * 4 * 3 * 9 * 8 * 6 and seen["out"].shape == (1, 3, 8, 6)


def test_the_flop_count_sees_the_onednn_products(monkeypatch: pytest.MonkeyPatch) -> None:
    """oneDNN's op is invisible to torch's counter: the count runs the products as bmm, then restores the setting."""
    import torch

    from tartanvo_ros.network import products

    if products.ONEDNN_LINEAR is None:
        pytest.skip("this torch build has no oneDNN linear op")
    monkeypatch.setattr(products, "use_onednn_products", True)
    transformed, kernels = torch.randn(36, 10, 4), torch.randn(36, 4, 3)
    assert bench._count_gflop(lambda: products.batched_product(transformed, kernels)) * 1e9 == 2 * 36 * 10 * 4 * 3
    a, b = torch.randn(16, 36), torch.randn(36, 50)  # a transform's product
    assert bench._count_gflop(lambda: products.matmul(a, b)) * 1e9 == 2 * 16 * 36 * 50
    assert products.use_onednn_products is True


def test_the_bmm_case_runs_bmm_products_and_restores_the_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    from tartanvo_ros.network import products

    monkeypatch.setattr(products, "use_onednn_products", True)
    seen = []
    step = bench._with_bmm_products(lambda i: seen.append(products.use_onednn_products))
    step(0)
    assert seen == [False] and products.use_onednn_products is True


def test_paced_compute_sleeps_to_the_period_and_times_only_the_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """The node benchmark's paced reference: one frame per period, each timed without the sleep after it."""
    import time

    from tartanvo_ros import bench_node, pipeline

    class FakeSession:
        def __init__(self, *args: object) -> None:
            pass

        def process(self, frame: object, stamp_ns: int, k: object) -> None:
            time.sleep(0.002)

    monkeypatch.setattr(pipeline, "VOSession", FakeSession)
    monkeypatch.setattr(pipeline, "recommended_torch_threads", lambda model: 1)
    start = time.perf_counter()
    times = bench_node._pipeline_compute_times_ms([None] * 6, None, None, period_s=0.05)
    elapsed = time.perf_counter() - start
    assert len(times) == 5 and all(2.0 <= t < 40.0 for t in times)
    assert elapsed >= 5 * 0.05 - 1e-3  # paced: the sleeps are there, but outside the timed work
    back_to_back = bench_node._pipeline_compute_times_ms([None] * 6, None, None)
    assert len(back_to_back) == 5 and sum(back_to_back) < 0.1 * 1e3


def test_the_machine_line_names_the_cpu_and_its_simd_flags(tmp_path) -> None:
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse avx2 fma avx512f\n")
    line = bench.machine_description(str(info))
    assert line.startswith("AMD EPYC (avx2 avx512f), ") and "matrix products: " in line
    info.write_text("processor\t: 0\nmodel name\t: Old CPU\nflags\t\t: fpu sse\n")
    assert bench.machine_description(str(info)).startswith("Old CPU (no AVX2), ")


def test_the_node_latency_ratio_splits_into_the_paced_compute_and_the_node() -> None:
    """p99 / compute = (paced p99 / compute) x (p99 / paced p99); a missing or zero time gives NaN, not an error."""
    import math

    from tartanvo_ros.bench_node import latency_split

    split = latency_split(30.0, 12.0, 24.0)
    assert split == {"p99_over_compute": 2.5, "paced_p99_over_compute": 2.0, "p99_over_paced_p99": 1.25}
    assert math.isclose(split["paced_p99_over_compute"] * split["p99_over_paced_p99"], split["p99_over_compute"])
    empty = latency_split(float("nan"), 12.0, 0.0)
    assert all(math.isnan(v) for v in empty.values())


def test_the_node_benchmark_runs_the_node_in_its_own_domain_with_its_outputs_fenced_off(monkeypatch: pytest.MonkeyPatch) -> None:
    """Whatever ROS_DOMAIN_ID the caller has (a robot's, say): the node gets the benchmark's domain, localhost-only
    discovery, remapped topics and no TF broadcast. Stopped at the node's start (nothing is run)."""
    import subprocess

    from tartanvo_ros import bench_node, checkpoint

    started: dict = {}

    class Started(Exception):
        pass

    def popen(args: list, env: dict, **kwargs: object) -> None:
        started.update(args=args, env=env)
        raise Started

    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")  # both restored afterwards, both overridden here
    monkeypatch.setattr(bench, "_rendered_frames", lambda frames: (None, None))
    monkeypatch.setattr(checkpoint, "load_checkpoint", lambda path: None)
    monkeypatch.setattr(bench_node, "_pipeline_compute_ms", lambda gray, k, model: 1.0)
    monkeypatch.setattr(subprocess, "Popen", popen)
    with pytest.raises(Started):
        bench_node.run_node_benchmark(frames=2, domain_id=53)
    env, args = started["env"], started["args"]
    assert env["ROS_DOMAIN_ID"] == "53" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    remapped = {a.split(":=")[0]: a.split(":=")[1] for a in args if ":=" in a and not a.startswith("publish_")}
    for topic in ("image", "camera_info", "/tartanvo/odom", "/tartanvo/pose", "/diagnostics"):
        assert remapped[topic].startswith("/tartanvo_bench_"), topic
    assert "publish_tf:=false" in args and "publish_path:=false" in args
