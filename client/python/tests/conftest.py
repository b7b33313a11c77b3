"""Fixtures: the real swarmgear-server binary on free loopback ports (plain with a bearer token,
and TLS with a self-signed certificate), a studies store in a temporary SQLite file, and the
`swarmgear` CLI for scenario files.

Binaries: `$SWARMGEAR_SERVER` (default `<target>/debug/swarmgear-server`) and `$SWARMGEAR_CLI`
(default `<target>/debug/swarmgear`), `<target>` being `$CARGO_TARGET_DIR` or the repository's
`target/`. A missing binary fails the suite with the build command; nothing is skipped.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import pathlib
import subprocess
import threading

import pytest

import swarmgear

REPO = pathlib.Path(__file__).resolve().parents[3]
EXAMPLES = REPO / "examples"
TOKEN = "test-token-5f1c"


def _binary(env: str, name: str) -> pathlib.Path:
    if os.environ.get(env):
        path = pathlib.Path(os.environ[env])
    else:
        target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
        path = target / "debug" / name
    if not path.is_file():
        pytest.fail(
            f"{name} not found at {path} (set {env}); build it with "
            "`cargo build -p swarmgear-server -p swarmgear-client --bins`",
            pytrace=False,
        )
    return path


class Server:
    """A running swarmgear-server; `address` is what it reported on stdout."""

    def __init__(self, binary: pathlib.Path, args: list[str], workdir: pathlib.Path, env: dict | None = None):
        self.log = workdir / "server.log"
        # The test controls every option: no SWARMGEAR_* from the caller's environment.
        extra = env or {}
        env = {k: v for k, v in os.environ.items() if not k.startswith("SWARMGEAR_")} | extra
        self.proc = subprocess.Popen(
            [str(binary), "--addr", "127.0.0.1:0", *args],
            stdout=subprocess.PIPE,
            stderr=open(self.log, "wb"),
            env=env,
        )
        line: list[str] = []
        reader = threading.Thread(target=lambda: line.append(self.proc.stdout.readline().decode()))
        reader.start()
        reader.join(timeout=60)
        first = line[0].strip() if line else ""
        if not first.startswith("listening on "):
            self.stop()
            pytest.fail(f"the server did not start ({first!r}):\n{self.log.read_text()}", pytrace=False)
        self.address = first[len("listening on "):]

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def _store_args(binary: pathlib.Path, tmp: pathlib.Path) -> list[str]:
    """`--store sqlite://…` when this build has it (the StudyService needs it)."""
    help_text = subprocess.run([str(binary), "--help"], capture_output=True, text=True).stdout
    return ["--store", f"sqlite://{tmp / 'studies.db'}"] if "--store" in help_text else []


@pytest.fixture(scope="session")
def server_binary() -> pathlib.Path:
    return _binary("SWARMGEAR_SERVER", "swarmgear-server")


@pytest.fixture(scope="session", autouse=True)
def cli_binary() -> pathlib.Path:
    path = _binary("SWARMGEAR_CLI", "swarmgear")
    os.environ["SWARMGEAR_CLI"] = str(path)
    return path


@pytest.fixture(scope="session")
def server(server_binary, tmp_path_factory):
    """The plain server with a bearer token (from a file) and a SQLite store."""
    tmp = tmp_path_factory.mktemp("server")
    (tmp / "token").write_text(TOKEN + "\n")
    s = Server(server_binary, ["--token-file", str(tmp / "token"), *_store_args(server_binary, tmp)], tmp)
    yield s
    s.stop()


@pytest.fixture(scope="session")
def client(server):
    with swarmgear.connect(server.address, token=TOKEN, timeout_s=60) as c:
        yield c


@pytest.fixture(scope="session")
def tls_cert(tmp_path_factory):
    """A self-signed certificate for localhost / 127.0.0.1: (cert path, key path)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    tmp = tmp_path_factory.mktemp("tls")
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "swarmgear test")])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(
            x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
            ),
            critical=False,
        )
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .sign(key, hashes.SHA256())
    )
    cert_path, key_path = tmp / "cert.pem", tmp / "key.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    return cert_path, key_path


@pytest.fixture(scope="session")
def tls_server(server_binary, tls_cert, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tls-server")
    (tmp / "token").write_text(TOKEN)
    cert, key = tls_cert
    s = Server(
        server_binary,
        ["--tls-cert", str(cert), "--tls-key", str(key), "--token-file", str(tmp / "token")],
        tmp,
    )
    yield s
    s.stop()
