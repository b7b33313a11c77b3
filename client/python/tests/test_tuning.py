"""The package against the TuningService and the transport: tokens, TLS, errors, scenarios."""

import math

import grpc
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool

import swarmgear
from swarmgear import pb

from conftest import TOKEN
from helpers import PAPER_SQUARE, paper_square_simulation


def test_simulate_paper_square_with_token(client):
    reply = client.simulate(paper_square_simulation())
    metrics = reply.swarm.metrics
    assert len(metrics.drones) == 3
    assert 0.0 < metrics.rms_error_m <= metrics.max_error_m
    # SPEC §6: the leader cruises at the profile's 0.65 m/s; the paper's link keeps the
    # followers within decimetres of their anchors.
    assert abs(metrics.leader_max_speed_m_s - 0.65) < 0.05
    assert metrics.rms_error_m < 0.3


@pytest.mark.parametrize("token", [None, "wrong-" + TOKEN])
def test_missing_or_wrong_token_is_unauthenticated(server, token):
    with swarmgear.connect(server.address, token=token, timeout_s=30) as c:
        with pytest.raises(swarmgear.RpcError) as info:
            c.simulate(paper_square_simulation())
    assert info.value.code() == grpc.StatusCode.UNAUTHENTICATED
    assert isinstance(info.value, grpc.RpcError)


def test_bad_input_names_the_field(client):
    request = paper_square_simulation()
    s = pb.swarmgear
    request.swarm.leader.CopyFrom(
        s.Trajectory(samples=s.SampledTrajectory(samples=[s.TrajectorySample(t=0.0, z=1.0), s.TrajectorySample(t=-1.0, z=1.0)]))
    )
    with pytest.raises(swarmgear.RpcError) as info:
        client.simulate(request)
    err = info.value
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
    fields = [v.field for v in err.field_violations]
    assert "swarm.leader.samples.samples[1].t" in fields, err
    assert err.status is not None and err.status.code == grpc.StatusCode.INVALID_ARGUMENT.value[0]


def test_tls_with_the_servers_certificate(tls_server, tls_cert):
    cert, _ = tls_cert
    with swarmgear.connect(tls_server.address, root_certificates=cert, token=TOKEN, timeout_s=30) as c:
        reply = c.simulate(paper_square_simulation())
    assert len(reply.swarm.metrics.drones) == 3
    # The same bytes given directly, and https:// implying TLS.
    with swarmgear.connect("https://" + tls_server.address, root_certificates=cert.read_bytes(), token=TOKEN) as c:
        assert math.isfinite(c.simulate(paper_square_simulation()).swarm.metrics.rms_error_m)


def test_tls_refuses_an_untrusted_certificate_and_plaintext(tls_server):
    # The system roots do not know a self-signed certificate.
    with swarmgear.connect(tls_server.address, tls=True, token=TOKEN, timeout_s=10) as c:
        with pytest.raises(swarmgear.RpcError) as info:
            c.simulate(paper_square_simulation())
    assert info.value.code() == grpc.StatusCode.UNAVAILABLE
    with swarmgear.connect(tls_server.address, token=TOKEN, timeout_s=10) as c:
        with pytest.raises(swarmgear.RpcError) as info:
            c.simulate(paper_square_simulation())
    assert info.value.code() == grpc.StatusCode.UNAVAILABLE


def test_scenario_file_becomes_the_request():
    r = swarmgear.load_request(PAPER_SQUARE)
    assert isinstance(r, pb.swarmgear.TuneFormationRequest)
    # The TOML's values: star of 3, circle of radius 0.6, drone omega 3.8, 200 evaluations.
    assert r.swarm.topology.preset.preset == pb.swarmgear.TOPOLOGY_PRESET_STAR
    assert r.swarm.topology.preset.followers == 3
    offsets = r.swarm.formation.offsets.offsets
    assert [round(math.hypot(o.x, o.y), 12) for o in offsets] == [0.6, 0.6, 0.6]
    assert r.swarm.drone.omega_d_rad_s == 3.8
    assert r.tuning.budget.evaluations == 200
    assert swarmgear.load_request(PAPER_SQUARE, seed=11).seed == 11


def test_bad_scenario_file_is_a_scenario_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[drone]\nomegaa = 3.0\n')
    with pytest.raises(swarmgear.ScenarioError) as info:
        swarmgear.load_request(bad, "formation")
    assert info.value.exit_code == 2
    assert "omegaa" in info.value.message


def test_missing_cli_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.delenv("SWARMGEAR_CLI")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(swarmgear.CliNotFoundError, match="SWARMGEAR_CLI"):
        swarmgear.load_request(PAPER_SQUARE)
    monkeypatch.setenv("SWARMGEAR_CLI", str(tmp_path / "nope"))
    with pytest.raises(swarmgear.CliNotFoundError, match="nope"):
        swarmgear.load_request(PAPER_SQUARE)


def test_stubs_stay_out_of_the_default_descriptor_pool():
    # googleapis-common-protos registers its own google/longrunning/operations.proto in the
    # default pool; the package's trimmed copy must not be there to clash with it.
    default = descriptor_pool.Default()
    with pytest.raises(KeyError):
        default.FindFileByName("google/longrunning/operations.proto")
    other = descriptor_pb2.FileDescriptorProto(name="google/longrunning/operations.proto", package="google.longrunning")
    other.message_type.add(name="Operation").field.add(
        name="name", number=1, type=descriptor_pb2.FieldDescriptorProto.TYPE_STRING, label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL
    )
    default.AddSerializedFile(other.SerializeToString())
    assert pb.operations.Operation.DESCRIPTOR.file.pool is pb.POOL
    assert pb.operations.Operation(name="operations/x").name == "operations/x"
