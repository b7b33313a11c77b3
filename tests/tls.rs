//! TLS and mutual TLS against the real server binary, with certificates generated in the test
//! (rcgen): a CA, a server leaf for `localhost`/127.0.0.1, a client leaf signed by the CA and one
//! signed by an unrelated CA.

use std::path::{Path, PathBuf};

use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, DnType, IsCa, KeyPair};
use swarmgear_proto::SERVICE_NAME;
use swarmgear_proto::v1::tuning_service_client::TuningServiceClient;
use swarmgear_tests::{ServerProcess, paper_square_simulate};
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Identity};
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};

/// A PEM certificate and its key.
struct Pem {
    cert: String,
    key: String,
}

/// A CA able to sign leaves.
struct Ca {
    issuer: CertifiedIssuer<'static, KeyPair>,
}

impl Ca {
    fn new(name: &str) -> Ca {
        let mut params = CertificateParams::new(Vec::<String>::new()).expect("CA params");
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.distinguished_name.push(DnType::CommonName, name);
        let key = KeyPair::generate().expect("CA key");
        Ca { issuer: CertifiedIssuer::self_signed(params, key).expect("CA certificate") }
    }

    fn pem(&self) -> String {
        self.issuer.pem()
    }

    /// A leaf for `names` (DNS names or IP addresses).
    fn leaf(&self, names: &[&str]) -> Pem {
        let params = CertificateParams::new(names.iter().map(|n| (*n).to_owned()).collect::<Vec<_>>())
            .expect("leaf params");
        let key = KeyPair::generate().expect("leaf key");
        let cert = params.signed_by(&key, &self.issuer).expect("leaf certificate");
        Pem { cert: cert.pem(), key: key.serialize_pem() }
    }
}

/// A fresh directory under the system's temporary directory, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!(
            "swarmgear-{tag}-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        std::fs::create_dir_all(&dir).expect("temp dir");
        TempDir(dir)
    }

    fn write(&self, name: &str, contents: &str) -> String {
        let path = self.0.join(name);
        std::fs::write(&path, contents).expect("write temp file");
        path.to_str().expect("UTF-8 temp path").to_owned()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The server's TLS flags for `server` (and `--tls-client-ca` for `client_ca`).
fn tls_args(dir: &TempDir, server: &Pem, client_ca: Option<&Ca>) -> Vec<String> {
    let mut args = vec![
        "--tls-cert".to_owned(),
        dir.write("server.pem", &server.cert),
        "--tls-key".to_owned(),
        dir.write("server.key", &server.key),
    ];
    if let Some(ca) = client_ca {
        args.extend(["--tls-client-ca".to_owned(), dir.write("client-ca.pem", &ca.pem())]);
    }
    args
}

/// A TLS channel trusting `ca`, presenting `identity` if given; the connection error otherwise.
async fn tls_channel(addr: std::net::SocketAddr, ca: &Ca, identity: Option<&Pem>) -> Result<Channel, String> {
    let mut tls =
        ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca.pem())).domain_name("localhost");
    if let Some(id) = identity {
        tls = tls.identity(Identity::from_pem(&id.cert, &id.key));
    }
    let endpoint = Channel::from_shared(format!("https://{addr}")).map_err(|e| e.to_string())?;
    let endpoint = endpoint.tls_config(tls).map_err(|e| e.to_string())?;
    endpoint.connect().await.map_err(|e| format!("{e:?}"))
}

/// Whether a health check and a Simulate both succeed over `channel`.
async fn serves(channel: Channel) -> Result<(), String> {
    let health = HealthClient::new(channel.clone())
        .check(HealthCheckRequest { service: SERVICE_NAME.into() })
        .await
        .map_err(|s| format!("health: {s:?}"))?;
    assert_eq!(health.into_inner().status(), ServingStatus::Serving);
    TuningServiceClient::new(channel)
        .simulate(paper_square_simulate(1))
        .await
        .map_err(|s| format!("simulate: {s:?}"))?;
    Ok(())
}

fn as_strs(args: &[String]) -> Vec<&str> {
    args.iter().map(String::as_str).collect()
}

#[tokio::test]
async fn tls_serves_a_client_that_trusts_the_ca_and_refuses_plaintext() {
    let dir = TempDir::new("tls");
    let ca = Ca::new("swarmgear test CA");
    let server_pem = ca.leaf(&["localhost", "127.0.0.1"]);
    let args = tls_args(&dir, &server_pem, None);
    let server = ServerProcess::start(&as_strs(&args)).expect("server starts");

    let channel = tls_channel(server.addr, &ca, None).await.expect("TLS handshake");
    serves(channel).await.expect("TLS client served");

    // A client of another CA does not trust the server.
    let other = Ca::new("another CA");
    assert!(tls_channel(server.addr, &other, None).await.is_err(), "a client of another CA connected");
    // Plaintext HTTP/2 gets no gRPC answer from a TLS port.
    let plain = Channel::from_shared(server.endpoint()).expect("URL").connect().await;
    if let Ok(plain) = plain {
        let reply = HealthClient::new(plain).check(HealthCheckRequest::default()).await;
        assert!(reply.is_err(), "a plaintext call was answered by the TLS server: {reply:?}");
    }
    let status = server.stop().expect("server stops");
    assert!(status.success(), "{status}");
}

#[tokio::test]
async fn mutual_tls_requires_a_client_certificate_signed_by_the_ca() {
    let dir = TempDir::new("mtls");
    let ca = Ca::new("swarmgear test CA");
    let server_pem = ca.leaf(&["localhost", "127.0.0.1"]);
    let args = tls_args(&dir, &server_pem, Some(&ca));
    let server = ServerProcess::start(&as_strs(&args)).expect("server starts");

    // No client certificate: the handshake (or the first call on it) fails.
    let anonymous = match tls_channel(server.addr, &ca, None).await {
        Ok(channel) => serves(channel).await,
        Err(e) => Err(e),
    };
    assert!(anonymous.is_err(), "a client without a certificate was served");

    // A certificate from another CA is refused too.
    let rogue = Ca::new("rogue CA").leaf(&["planner"]);
    let rogue_result = match tls_channel(server.addr, &ca, Some(&rogue)).await {
        Ok(channel) => serves(channel).await,
        Err(e) => Err(e),
    };
    assert!(rogue_result.is_err(), "a client certificate of another CA was accepted");

    // One signed by the CA is served.
    let client = ca.leaf(&["planner"]);
    let channel = tls_channel(server.addr, &ca, Some(&client)).await.expect("mutual TLS handshake");
    serves(channel).await.expect("client with a CA-signed certificate served");
    let status = server.stop().expect("server stops");
    assert!(status.success(), "{status}");
}

#[test]
fn a_client_ca_without_a_server_certificate_is_a_usage_error() {
    let dir = TempDir::new("ca-only");
    let ca = Ca::new("swarmgear test CA");
    let path = dir.write("ca.pem", &ca.pem());
    let out = std::process::Command::new(swarmgear_tests::server_binary().expect("server binary"))
        .args(["--addr", "127.0.0.1:0", "--tls-client-ca", &path])
        .output()
        .expect("server runs");
    assert_eq!(out.status.code(), Some(2), "clap's usage error: {out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--tls-cert"), "{out:?}");
    assert!(Path::new(&path).is_file());
}
