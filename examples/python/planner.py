#!/usr/bin/env python3
"""An example planner that talks to swarmgear-server with stock grpcio.

Stubs are generated at run time (grpcio-tools) from the same proto the Rust server is built
from, into a temporary directory, so the contract is exercised from a second language. It checks
standard health, that bad input is rejected with INVALID_ARGUMENT naming the field, and calls
Simulate on the SPEC's paper-square scenario.

Usage: planner.py --addr 127.0.0.1:50051 [--token TOKEN]
"""

import argparse
import math
import os
import pathlib
import sys
import tempfile

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_tools import protoc

SERVICE = "swarmgear.v1.TuningService"
PROTO_ROOT = pathlib.Path(__file__).resolve().parents[2] / "proto"
PROTO_FILE = "swarmgear/v1/swarmgear.proto"
TIMEOUT_S = 60.0


def generate_stubs(out_dir):
    """Runs protoc from grpcio-tools on the contract and makes the stubs importable."""
    include = pathlib.Path(protoc.__file__).parent / "_proto"
    code = protoc.main([
        "grpc_tools.protoc",
        f"-I{PROTO_ROOT}",
        f"-I{include}",
        f"--python_out={out_dir}",
        f"--grpc_python_out={out_dir}",
        PROTO_FILE,
    ])
    if code != 0:
        raise RuntimeError(f"protoc failed with exit code {code}")
    sys.path.insert(0, str(out_dir))
    from swarmgear.v1 import swarmgear_pb2, swarmgear_pb2_grpc  # noqa: E402
    return swarmgear_pb2, swarmgear_pb2_grpc


def paper_square_request(pb):
    """Star of three followers on the 0.6 m triangle, the paper's impedance set (SPEC §3, §6)."""
    return pb.SimulateRequest(
        swarm=pb.SwarmSimulation(
            leader=pb.Trajectory(paper_square=pb.PaperSquare()),
            swarm=pb.SwarmSetup(
                topology=pb.Topology(
                    preset=pb.PresetTopology(preset=pb.TOPOLOGY_PRESET_STAR, followers=3)),
                formation=pb.Formation(polygon=pb.RegularPolygon(circumradius_m=0.6)),
                control_period_s=0.025,
            ),
            impedance=pb.ImpedanceParams(
                mass_kg=1.9, damping_n_s_m=12.6, stiffness_n_m=20.88, velocity_gain_n_s_m=-12.0),
        ),
        seed=1,
    )


def check_health(channel, metadata):
    stub = health_pb2_grpc.HealthStub(channel)
    for name in ("", SERVICE):
        reply = stub.Check(health_pb2.HealthCheckRequest(service=name), timeout=TIMEOUT_S,
                           metadata=metadata)
        if reply.status != health_pb2.HealthCheckResponse.SERVING:
            raise AssertionError(f"health of {name or '<server>'!r} is {reply.status}, not SERVING")
        print(f"health {name or '<server>'}: SERVING")


def check_bad_input(pb, stub, metadata):
    """A trajectory whose second sample goes back in time must be named in the error."""
    request = paper_square_request(pb)
    request.swarm.leader.CopyFrom(pb.Trajectory(samples=pb.SampledTrajectory(samples=[
        pb.TrajectorySample(t=0.0, z=1.0),
        pb.TrajectorySample(t=-1.0, z=1.0),
    ])))
    try:
        stub.Simulate(request, timeout=TIMEOUT_S, metadata=metadata)
    except grpc.RpcError as err:
        if err.code() != grpc.StatusCode.INVALID_ARGUMENT:
            raise AssertionError(f"bad input gave {err.code()}, not INVALID_ARGUMENT") from err
        field = "swarm.leader.samples.samples[1].t"
        if field not in err.details():
            raise AssertionError(f"error {err.details()!r} does not name {field}") from err
        print(f"bad input: INVALID_ARGUMENT naming {field}")
        return
    raise AssertionError("a non-monotonic trajectory was accepted")


def check_simulate(pb, stub, metadata):
    """Simulates paper-square and checks the metrics are plausible (SPEC section 6)."""
    reply = stub.Simulate(paper_square_request(pb), timeout=TIMEOUT_S, metadata=metadata)
    if reply.WhichOneof("result") != "swarm":
        raise AssertionError(f"expected a swarm result, got {reply.WhichOneof('result')}")
    metrics = reply.swarm.metrics
    if len(metrics.drones) != 3:
        raise AssertionError(f"expected metrics for 3 followers, got {len(metrics.drones)}")
    values = [metrics.rms_error_m, metrics.max_error_m, metrics.max_speed_m_s]
    if not all(math.isfinite(v) and v >= 0.0 for v in values) or metrics.rms_error_m <= 0.0:
        raise AssertionError(f"implausible metrics: {metrics}")
    if metrics.max_error_m < metrics.rms_error_m:
        raise AssertionError("max error below RMS error")
    # The paper's link keeps the followers within decimetres of their anchors, and the leader
    # cruises at the profile's 0.65 m/s.
    if metrics.rms_error_m > 0.3:
        raise AssertionError(f"formation RMS error {metrics.rms_error_m} m is implausibly large")
    if abs(metrics.leader_max_speed_m_s - 0.65) > 0.05:
        raise AssertionError(f"leader peak speed {metrics.leader_max_speed_m_s} m/s, expected 0.65")
    print(f"simulate paper-square (star): rms {metrics.rms_error_m:.4f} m, "
          f"max {metrics.max_error_m:.4f} m, max speed {metrics.max_speed_m_s:.3f} m/s, "
          f"delay {metrics.delay_s:.2f} s")
    for d in metrics.drones:
        print(f"  follower {d.follower}: mean x {d.x.mean_m:.3f} y {d.y.mean_m:.3f}, "
              f"max x {d.x.max_m:.3f} y {d.y.max_m:.3f}")
    return True


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--addr", default="127.0.0.1:50051", help="server address host:port")
    parser.add_argument("--token", default=os.environ.get("SWARMGEAR_TOKEN"),
                        help="bearer token, if the server requires one")
    args = parser.parse_args()
    metadata = [("authorization", f"Bearer {args.token}")] if args.token else None

    passed = failed = skipped = 0
    with tempfile.TemporaryDirectory(prefix="swarmgear-stubs-") as tmp:
        pb, pb_grpc = generate_stubs(pathlib.Path(tmp))
        with grpc.insecure_channel(args.addr) as channel:
            grpc.channel_ready_future(channel).result(timeout=TIMEOUT_S)
            stub = pb_grpc.TuningServiceStub(channel)
            checks = [
                ("health", lambda: check_health(channel, metadata)),
                ("bad input", lambda: check_bad_input(pb, stub, metadata)),
                ("simulate", lambda: check_simulate(pb, stub, metadata)),
            ]
            for name, check in checks:
                try:
                    outcome = check()
                except (AssertionError, grpc.RpcError) as err:
                    failed += 1
                    detail = f"{err.code()}: {err.details()}" if isinstance(err, grpc.RpcError) else err
                    print(f"FAILED {name}: {detail}", file=sys.stderr)
                    continue
                if outcome is False:
                    skipped += 1
                else:
                    passed += 1
    print(f"interop: {passed} passed, {failed} failed, {skipped} skipped")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
