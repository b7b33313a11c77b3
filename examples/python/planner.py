#!/usr/bin/env python3
"""An example planner on the `swarmgear` Python package (client/python), against a running
swarmgear-server.

It checks standard health, that bad input is rejected with INVALID_ARGUMENT naming the field,
calls Simulate on the SPEC's paper-square scenario, and, when the server keeps studies, tunes
paper-square as a study (small budget) and prints the schedule's shape.

Usage: planner.py --addr 127.0.0.1:50051 [--token TOKEN] [--tls --ca FILE] [--no-study]
"""

import argparse
import math
import os
import pathlib
import sys

import grpc
from google.protobuf import json_format
from grpc_health.v1 import health_pb2, health_pb2_grpc

import swarmgear
from swarmgear import pb

SERVICE = "swarmgear.v1.TuningService"
PAPER_SQUARE = pathlib.Path(__file__).resolve().parents[1] / "paper-square.toml"


def paper_square_request():
    """Star of three followers on the 0.6 m triangle, the paper's impedance set (SPEC §3, §6)."""
    s = pb.swarmgear
    return s.SimulateRequest(
        swarm=s.SwarmSimulation(
            leader=s.Trajectory(paper_square=s.PaperSquare()),
            swarm=s.SwarmSetup(
                topology=s.Topology(preset=s.PresetTopology(preset=s.TOPOLOGY_PRESET_STAR, followers=3)),
                formation=s.Formation(polygon=s.RegularPolygon(circumradius_m=0.6)),
                control_period_s=0.025,
            ),
            impedance=s.ImpedanceParams(
                mass_kg=1.9, damping_n_s_m=12.6, stiffness_n_m=20.88, velocity_gain_n_s_m=-12.0),
        ),
        seed=1,
    )


def check_health(client):
    stub = health_pb2_grpc.HealthStub(client.channel)
    for name in ("", SERVICE):
        reply = client.call(stub.Check, health_pb2.HealthCheckRequest(service=name))
        if reply.status != health_pb2.HealthCheckResponse.SERVING:
            raise AssertionError(f"health of {name or '<server>'!r} is {reply.status}, not SERVING")
        print(f"health {name or '<server>'}: SERVING")


def check_bad_input(client):
    """A trajectory whose second sample goes back in time must be named in the error."""
    s = pb.swarmgear
    request = paper_square_request()
    request.swarm.leader.CopyFrom(s.Trajectory(samples=s.SampledTrajectory(samples=[
        s.TrajectorySample(t=0.0, z=1.0),
        s.TrajectorySample(t=-1.0, z=1.0),
    ])))
    try:
        client.simulate(request)
    except swarmgear.RpcError as err:
        if err.code() != grpc.StatusCode.INVALID_ARGUMENT:
            raise AssertionError(f"bad input gave {err.code()}, not INVALID_ARGUMENT") from err
        field = "swarm.leader.samples.samples[1].t"
        if field not in [v.field for v in err.field_violations]:
            raise AssertionError(f"the field violations {err.field_violations} do not name {field}") from err
        print(f"bad input: INVALID_ARGUMENT naming {field}")
        return
    raise AssertionError("a non-monotonic trajectory was accepted")


def check_simulate(client):
    """Simulates paper-square and checks the metrics are plausible (SPEC section 6)."""
    reply = client.simulate(paper_square_request())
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


def check_study(client):
    """Tunes paper-square (from its TOML, 30 evaluations) as a study and reads its schedule."""
    spec = json_format.MessageToDict(swarmgear.load_request(PAPER_SQUARE, "formation"))
    spec["tuning"]["budget"] = {"evaluations": 30, "starts": 1}
    spec["tuning"]["referenceEvaluations"] = 0

    def progress(m):
        print(f"  study {m.study}: {m.evaluations_done}/{m.evaluations_budget} evaluations")

    result = client.tune(spec, kind="formation", display_name="planner.py paper-square",
                         progress=progress, poll_s=0.25)
    p = result.params
    print(f"tuned {result.study}: omega_n {p.omega_n_rad_s:.3f} rad/s, K_v {p.velocity_gain_n_s_m:.3f} N s/m")
    for follower, track in result.drone_schedule().items():
        print(f"  follower {follower}: {track.position.shape[0]} setpoints over {track.t[-1]:.1f} s")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--addr", default="127.0.0.1:50051", help="server address host:port")
    parser.add_argument("--token", default=os.environ.get("SWARMGEAR_TOKEN"),
                        help="bearer token, if the server requires one")
    parser.add_argument("--tls", action="store_true", help="connect with TLS")
    parser.add_argument("--ca", help="PEM file of the CA that signed the server's certificate")
    parser.add_argument("--no-study", action="store_true",
                        help="skip the study check (a server without a store)")
    args = parser.parse_args()

    passed = failed = skipped = 0
    with swarmgear.connect(args.addr, tls=args.tls, root_certificates=args.ca, token=args.token) as client:
        grpc.channel_ready_future(client.channel).result(timeout=client.timeout_s)
        checks = [
            ("health", lambda: check_health(client)),
            ("bad input", lambda: check_bad_input(client)),
            ("simulate", lambda: check_simulate(client)),
            ("study", None if args.no_study else lambda: check_study(client)),
        ]
        for name, check in checks:
            if check is None:
                skipped += 1
                print(f"SKIPPED {name} (--no-study)")
                continue
            try:
                check()
            except (AssertionError, swarmgear.Error) as err:
                failed += 1
                print(f"FAILED {name}: {err}", file=sys.stderr)
                continue
            passed += 1
    print(f"interop: {passed} passed, {failed} failed, {skipped} skipped")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
