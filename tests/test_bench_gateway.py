"""tools/bench_gateway.py's model of SocketCAN's kernel (firmware_model/pipebus.py): the
service on the host, against a generator process, runs its SocketCAN path (native cyclic
tasks whose counters advance on their echoes, filters outside the process).

What is asserted holds on any machine, however loaded: what was sent and how it was taken
(no timing: a busy machine delays the loop, and a late decision is a repeated counter,
which tools/bench.py gateway counts)."""

import bench_gateway


def test_service_runs_its_socketcan_path_against_the_kernel_model():
    r = bench_gateway.run_offered(2000.0, 3.0, record=False, kernel=True)
    gen = r["generator"]
    # the kernel took the filler: it never reached the gateway's socket
    assert gen["filtered_by_kernel"] > 0 and r["lost"] == 0
    # the broadcast manager sent GatewayLimits and looped it back to us; the service took
    # those as echoes (not as spoofed frames) and advanced the counter on them, by one
    assert gen["limits_frames"] > 0 and gen["looped_back"] > 0
    assert r["stats"]["echoes"] > 0
    assert gen["limits_counter_jumps"] == 0
    assert gen["limits_counter_repeats"] < gen["limits_frames"]  # it did advance
    assert r["mode_at_end"] == "NORMAL"
    assert r["limits_at_end_pct"] == [100.0] * 8
    assert not any(key.startswith("fault:") for key in r["events"])


def test_a_fault_without_a_stop_before_the_next_fault_is_missed_not_late():
    # stops 5 ms after the first and third fault; none for the second: the stop after it
    # is the third's, not a 3.2 s answer to the second
    latencies, missed = bench_gateway.stop_latencies([1.0, 4.2, 7.4], [1.005, 7.405])
    assert [round(x, 6) for x in latencies] == [0.005, 0.005]
    assert missed == 1
    assert bench_gateway.stop_latencies([1.0], []) == ([], 1)
    # nor is the shutdown's GatewayStop at the end an answer to the last fault
    latencies, missed = bench_gateway.stop_latencies([1.0, 4.2], [1.005, 6.0])
    assert [round(x, 6) for x in latencies] == [0.005] and missed == 1
