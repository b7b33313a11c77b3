"""Client-side load balancing over replicas sharing one PostgreSQL store: grpcio's
`round_robin` policy over two loopback `swarmgear-server --workers 1` replicas spreads the calls
over both, a sweep study started through the balanced channel finishes (its units run on the
replicas' workers), and with one replica killed the channel goes on through the other.

Needs the PostgreSQL test server that `scripts/test-all.sh` starts (`SWARMGEAR_TEST_POSTGRES`);
without it the module is skipped with that reason (CI always has it)."""

import json
import os
import subprocess
import time
import uuid

import grpc
import pytest

import swarmgear
from swarmgear import pb

from conftest import Server
from helpers import paper_square_simulation, small_formation

PG = os.environ.get("SWARMGEAR_TEST_POSTGRES", "")
if not PG and os.environ.get("CI"):
    raise RuntimeError("PostgreSQL is required in CI: set SWARMGEAR_TEST_POSTGRES")
pytestmark = pytest.mark.skipif(not PG, reason="SWARMGEAR_TEST_POSTGRES is not set (scripts/postgres.sh start)")


@pytest.fixture(scope="module")
def replicas(server_binary, tmp_path_factory):
    name = f"py_{uuid.uuid4().hex[:12]}"
    subprocess.run(["psql", PG, "-q", "-c", f"CREATE DATABASE {name}"], check=True)
    store = PG.rsplit("/", 1)[0] + "/" + name
    servers = [
        Server(
            server_binary,
            ["--store", store, "--workers", "1", "--lease-s", "2"],
            tmp_path_factory.mktemp(f"r{i}"),
            # Answered calls are logged at debug: the test counts them per replica.
            env={"RUST_LOG": "info,swarmgear_server::call=debug"},
        )
        for i in range(2)
    ]
    yield servers
    for s in servers:
        s.stop()


def answered(server: Server) -> int:
    return server.log.read_text().count("call answered")


def test_round_robin_spreads_calls_and_survives_a_dead_replica(replicas):
    addresses = ",".join(s.address for s in replicas)
    # An `ipv4:` list makes the whole list the HTTP/2 :authority, which the server's HTTP/2
    # stack refuses (a comma is not a valid authority): name one.
    # A killed replica's connection can still take a call before the channel sees it close (seen
    # under load: UNAVAILABLE, "Socket closed"): a client of replicas retries UNAVAILABLE, as
    # gRPC's retry policy does, and these calls are idempotent.
    retry = {
        "methodConfig": [
            {
                "name": [{"service": "swarmgear.v1.TuningService"}, {"service": "swarmgear.v1.StudyService"}],
                "retryPolicy": {
                    "maxAttempts": 4,
                    "initialBackoff": "0.05s",
                    "maxBackoff": "0.5s",
                    "backoffMultiplier": 2,
                    "retryableStatusCodes": ["UNAVAILABLE"],
                },
            }
        ]
    }
    client = swarmgear.connect(
        f"ipv4:{addresses}",
        options=[
            ("grpc.lb_policy_name", "round_robin"),
            ("grpc.default_authority", "swarmgear"),
            ("grpc.enable_retries", 1),
            ("grpc.service_config", json.dumps(retry)),
        ],
    )
    # round_robin connects its subchannels in the background and sends every call to the ready
    # ones: until the second replica's connection is up, all calls go to the first (seen in CI:
    # [10, 0]). Call until both have answered (at most 10 s), then count the spread.
    first = [answered(s) for s in replicas]
    deadline = time.monotonic() + 10.0
    while any(answered(s) == f for s, f in zip(replicas, first)):
        assert time.monotonic() < deadline, "the balanced channel never reached both replicas"
        client.simulate(paper_square_simulation())
        time.sleep(0.02)
    before = [answered(s) for s in replicas]
    for _ in range(10):
        client.simulate(paper_square_simulation())
    spread = [answered(s) - b for s, b in zip(replicas, before)]
    assert all(n >= 3 for n in spread), f"calls per replica: {spread}"

    spec = small_formation(evaluations=20, seed=3)
    spec["tuning"]["sweep"] = {"controllers": ["CONTROLLER_KIND_IMPEDANCE", "CONTROLLER_KIND_APF"]}
    result = client.tune(spec, kind="formation", display_name="balanced sweep", poll_s=0.05)
    assert result.metadata.state == pb.studies.STUDY_STATE_SUCCEEDED
    assert len(result.response.candidates) == 2

    replicas[0].proc.kill()
    replicas[0].proc.wait()
    for _ in range(5):
        client.simulate(paper_square_simulation())
    assert client.study(result.study).state == pb.studies.STUDY_STATE_SUCCEEDED
    client.close()
