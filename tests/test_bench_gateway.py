"""tools/bench_gateway.py's model of SocketCAN's kernel (KernelPipeBus): the service on the
host, against a generator process, runs its SocketCAN path (native cyclic tasks whose
counters advance on their echoes, filters outside the process)."""

import bench_gateway


def test_service_runs_its_socketcan_path_against_the_kernel_model():
    seconds = 3.0
    r = bench_gateway.run_offered(2000.0, seconds, record=False, kernel=True)
    gen = r["generator"]
    # the kernel took the filler: about the sensors' 910 frames/s plus our echoes reach us
    assert gen["filtered_by_kernel"] > 0.3 * gen["sent"]
    assert r["frames_in_fps"] < 1500.0
    # the broadcast manager sent GatewayLimits every 10 ms and looped it back to us; the
    # service took those as echoes (not as spoofed frames) and advanced the counter on them
    assert gen["limits_frames"] >= 0.8 * seconds / 0.010
    assert r["stats"]["echoes"] >= 0.5 * gen["looped_back"] > 0
    assert gen["limits_counter_jumps"] == 0
    assert gen["limits_counter_repeats"] < 0.2 * gen["limits_frames"]
    assert r["mode_at_end"] == "NORMAL"
    assert r["limits_at_end_pct"] == [100.0] * 8
    assert not any(key.startswith("fault:") for key in r["events"])
