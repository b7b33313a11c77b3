//! Shared helpers for the workspace integration tests: the real `swarmgear-server` binary,
//! started on an ephemeral loopback port, its address read from its first stdout line.

pub mod http;

use std::io::{self, BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::sync::mpsc;
use std::time::Duration;

use swarmgear_proto::v1;

/// How long the server may take to print its address.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// How long the server may take to exit after SIGTERM (its default grace period is 5 s).
const STOP_TIMEOUT: Duration = Duration::from_secs(30);

/// A running server; killed on drop unless stopped with [`ServerProcess::stop`].
#[derive(Debug)]
pub struct ServerProcess {
    child: Option<Child>,
    /// The address it listens on.
    pub addr: SocketAddr,
    /// Its own `SWARMGEAR_HOME`: the default study store of a server started without `--store`
    /// lives (and goes) with it, so tests never share a store by accident.
    _home: tempfile::TempDir,
}

impl ServerProcess {
    /// Starts the server on 127.0.0.1:0 with extra command-line `args` (e.g. `["--token", "t"]`).
    pub fn start(args: &[&str]) -> io::Result<Self> {
        Self::start_with_env(args, &[])
    }

    /// [`ServerProcess::start`] with extra environment variables (e.g. `RAYON_NUM_THREADS`).
    pub fn start_with_env(args: &[&str], env: &[(&str, &str)]) -> io::Result<Self> {
        Self::spawn("127.0.0.1:0", args, env, Stdio::inherit()).map(|(server, _)| server)
    }

    /// Starts the server on `addr` with `args`, its stderr lines sent to the returned receiver
    /// (they end when the process exits).
    pub fn start_capturing(addr: &str, args: &[&str]) -> io::Result<(Self, mpsc::Receiver<String>)> {
        let (server, stderr) = Self::spawn(addr, args, &[], Stdio::piped())?;
        stderr.ok_or_else(|| io::Error::other("no stderr pipe")).map(|rx| (server, rx))
    }

    fn spawn(
        addr: &str,
        args: &[&str],
        env: &[(&str, &str)],
        stderr: Stdio,
    ) -> io::Result<(Self, Option<mpsc::Receiver<String>>)> {
        let home = tempfile::tempdir()?;
        let mut child = Command::new(server_binary()?)
            .args(["--addr", addr])
            .args(args)
            .env("SWARMGEAR_HOME", home.path())
            .env_remove("SWARMGEAR_STORE")
            .env("RUST_LOG", std::env::var("SWARMGEAR_TEST_LOG").unwrap_or_else(|_| "warn".into()))
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()?;
        let stderr_lines = child.stderr.take().map(|pipe| {
            let (tx, rx) = mpsc::channel();
            std::thread::spawn(move || {
                for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
            rx
        });
        let stdout = child.stdout.take().ok_or_else(|| io::Error::other("no stdout pipe"))?;
        // Read on a thread so a server that never prints cannot hang the test.
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(stdout);
            let mut line = String::new();
            let _ = tx.send(reader.read_line(&mut line).map(|_| line));
            // Keep draining so the server never blocks on a full pipe.
            let _ = io::copy(&mut reader, &mut io::sink());
        });
        let line = match rx.recv_timeout(STARTUP_TIMEOUT) {
            Ok(line) => line?,
            Err(_) => {
                let _ = child.kill();
                return Err(io::Error::new(io::ErrorKind::TimedOut, "the server did not print its address"));
            }
        };
        let addr = line
            .trim()
            .strip_prefix("listening on ")
            .and_then(|a| a.parse().ok())
            .ok_or_else(|| io::Error::other(format!("unexpected first line {line:?}")))?;
        Ok((Self { child: Some(child), addr, _home: home }, stderr_lines))
    }

    /// The `http://` URL a tonic `Channel` connects to.
    pub fn endpoint(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Kills the process at once (SIGKILL, as `kill -9`), with no chance to clean up.
    pub fn kill_9(mut self) -> io::Result<()> {
        let mut child = self.child.take().ok_or_else(|| io::Error::other("already stopped"))?;
        child.kill()?;
        child.wait().map(|_| ())
    }

    /// Sends SIGTERM and waits for the graceful shutdown to finish.
    pub fn stop(mut self) -> io::Result<ExitStatus> {
        let mut child = self.child.take().ok_or_else(|| io::Error::other("already stopped"))?;
        let status = Command::new("kill").args(["-TERM", &child.id().to_string()]).status()?;
        if !status.success() {
            let _ = child.kill();
        }
        // The server bounds its own drain by the grace period; this bound only keeps a broken
        // server from hanging the test run.
        for _ in 0..(STOP_TIMEOUT.as_millis() / 10) {
            if let Some(status) = child.try_wait()? {
                return Ok(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = child.kill();
        let _ = child.wait();
        Err(io::Error::new(io::ErrorKind::TimedOut, "the server did not stop after SIGTERM"))
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The server binary, as `cargo test --workspace` builds it (see [`workspace_binary`]), or the
/// one `SWARMGEAR_SERVER_BINARY` names (benches run a release build that way).
pub fn server_binary() -> io::Result<PathBuf> {
    if let Some(path) = std::env::var_os("SWARMGEAR_SERVER_BINARY") {
        return Ok(PathBuf::from(path));
    }
    workspace_binary("swarmgear-server")
}

/// The workspace's binaries, built at most once per test run by `cargo test --workspace --no-run`
/// with the cargo that runs the tests, then found beside the test executable.
///
/// Why that command and not `cargo build -p <package>`: a test crate cannot depend on another
/// package's binary, and a `-p` build resolves a different feature set from the workspace's
/// test build, so it recompiled tokio, tonic, sqlx and the rest a second time (minutes in CI)
/// and overwrote the binary the workspace build had just linked. `cargo test --workspace` already
/// links every binary of a package with integration tests, with the workspace's features; run
/// after it, this command finds them fresh and only checks, and run alone (one test crate, or a
/// source edited since) it builds what is stale, so a test never runs an old binary.
fn workspace_binary(name: &str) -> io::Result<PathBuf> {
    static BUILT: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let profile_dir = BUILT.get_or_init(build_workspace).clone().map_err(io::Error::other)?;
    let binary = profile_dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if binary.is_file() {
        Ok(binary)
    } else {
        Err(io::Error::other(format!("{} was not built", binary.display())))
    }
}

/// Runs `cargo test --workspace --no-run` and returns the profile directory the binaries are in.
fn build_workspace() -> Result<PathBuf, String> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut command = Command::new(cargo);
    command
        .args(["test", "--workspace", "--locked", "--no-run", "--quiet", "--manifest-path"])
        .arg(&manifest);
    // `cargo test` runs this process with its package's variables set (CARGO_MANIFEST_DIR, …);
    // build scripts that watch one (ring's watches CARGO_MANIFEST_DIR) would see it changed and
    // rebuild half the tree, then the next outer `cargo test` would rebuild it back.
    for (name, _) in std::env::vars_os() {
        let name = name.to_string_lossy();
        let per_package = [
            "CARGO_MANIFEST_DIR",
            "CARGO_MANIFEST_PATH",
            "CARGO_CRATE_NAME",
            "CARGO_BIN_NAME",
            "CARGO_TARGET_TMPDIR",
            "CARGO_PRIMARY_PACKAGE",
            "OUT_DIR",
        ]
        .contains(&name.as_ref());
        if per_package || name.starts_with("CARGO_PKG_") || name.starts_with("CARGO_BIN_EXE_") {
            command.env_remove(name.as_ref());
        }
    }
    let status = command.status().map_err(|e| format!("running cargo test --no-run: {e}"))?;
    if !status.success() {
        return Err(format!("cargo test --workspace --no-run failed: {status}"));
    }
    // The test executable lives in <target>/debug/deps; the binaries in <target>/debug.
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    exe.parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .ok_or_else(|| "test executable has no profile directory".to_owned())
}

/// Fixture: `Simulate` on the SPEC's paper-square with the paper's link (M 1.9, D 12.6, K 20.88,
/// K_v −12) over the star of three followers.
pub fn paper_square_simulate(seed: u64) -> v1::SimulateRequest {
    use v1::{simulate_request, swarm_simulation};
    v1::SimulateRequest {
        scenario: Some(simulate_request::Scenario::Swarm(v1::SwarmSimulation {
            leader: Some(paper_square()),
            swarm: Some(star_setup(3)),
            controller: Some(swarm_simulation::Controller::Impedance(v1::ImpedanceParams {
                mass_kg: 1.9,
                damping_n_s_m: 12.6,
                stiffness_n_m: 20.88,
                velocity_gain_n_s_m: -12.0,
                ..Default::default()
            })),
        })),
        seed,
        include_trace: false,
    }
}

/// Fixture: the paper-square leader trajectory (generator defaults).
pub fn paper_square() -> v1::Trajectory {
    v1::Trajectory {
        kind: Some(v1::trajectory::Kind::PaperSquare(v1::PaperSquare::default())),
        sample_period_s: None,
    }
}

/// Fixture: `n` followers linked by `preset`, with the default formation and drones.
pub fn preset_setup(preset: v1::TopologyPreset, n: u32) -> v1::SwarmSetup {
    v1::SwarmSetup {
        topology: Some(v1::Topology {
            kind: Some(v1::topology::Kind::Preset(v1::PresetTopology {
                preset: preset as i32,
                followers: n,
            })),
        }),
        ..Default::default()
    }
}

/// Fixture: a star of `n` followers with the default formation and drones.
pub fn star_setup(n: u32) -> v1::SwarmSetup {
    preset_setup(v1::TopologyPreset::Star, n)
}

/// Fixture: `n` followers linked as a ring (the general, per-follower simulation path: a tuning
/// over it is not sped up by the symmetric star's one-drone run or its candidate lanes, so the
/// "long tuning" fixtures stay long).
pub fn ring_setup(n: u32) -> v1::SwarmSetup {
    preset_setup(v1::TopologyPreset::Ring, n)
}

/// Fixture: a formation tuning on paper-square with `evaluations` evaluations in one start.
pub fn paper_square_tuning(evaluations: u32, seed: u64) -> v1::TuneFormationRequest {
    v1::TuneFormationRequest {
        leader: Some(paper_square()),
        swarm: Some(star_setup(3)),
        tuning: Some(v1::FormationTuning {
            budget: Some(v1::Budget { evaluations: Some(evaluations), starts: Some(1), solver: 0 }),
            ..Default::default()
        }),
        seed,
        schedule: None,
    }
}

/// Every connected graph over the leader and three followers (nodes 0..=3), by edge subset
/// (38 of them).
pub fn connected_graphs() -> Vec<Vec<(u32, u32)>> {
    let all = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let mut graphs = Vec::new();
    for mask in 1u32..(1 << all.len()) {
        let edges: Vec<(u32, u32)> =
            all.iter().enumerate().filter(|(i, _)| mask & (1 << i) != 0).map(|(_, e)| *e).collect();
        let mut reached = vec![0u32];
        while let Some(extra) =
            edges.iter().find_map(|&(a, b)| match (reached.contains(&a), reached.contains(&b)) {
                (true, false) => Some(b),
                (false, true) => Some(a),
                _ => None,
            })
        {
            reached.push(extra);
        }
        if reached.len() == 4 {
            graphs.push(edges);
        }
    }
    graphs
}

/// Fixture: a sweep on paper-square over the first `graphs` of [`connected_graphs`] and the APF
/// (`graphs + 1` candidates), `evaluations` per candidate in one start.
pub fn paper_square_sweep(graphs: usize, evaluations: u32, seed: u64) -> v1::TuneFormationRequest {
    let mut request = paper_square_tuning(evaluations, seed);
    let topologies = connected_graphs()
        .into_iter()
        .take(graphs)
        .map(|edges| v1::Topology {
            kind: Some(v1::topology::Kind::Edges(v1::EdgeList {
                followers: 3,
                edges: edges.into_iter().map(|(a, b)| v1::Edge { a, b }).collect(),
            })),
        })
        .collect();
    if let Some(t) = request.tuning.as_mut() {
        t.sweep = Some(v1::FormationSweep {
            topologies,
            controllers: vec![v1::ControllerKind::Impedance as i32, v1::ControllerKind::Apf as i32],
            ..Default::default()
        });
    }
    request
}

/// Fixture: a small gait tuning as the domain call — the shoulder-step gait only, one noise
/// trial per evaluation, a 0.5 m walk, `evaluations` evaluations in one start.
pub fn small_gait_call(evaluations: usize, seed: u64) -> swarmgear_proto::convert::GaitCall {
    use swarmgear_optimizer::gait_tuning::{GaitBudget, GaitTuningRequest};
    let request = GaitTuningRequest {
        gaits: vec![swarmgear_model::gait::GaitType::Type2],
        trials: 1,
        distance_m: 0.5,
        budget: GaitBudget { max_evaluations: evaluations, starts: 1, ..GaitBudget::default() },
        seed,
        ..GaitTuningRequest::default()
    };
    swarmgear_proto::convert::GaitCall { request, schedule_limits: Default::default() }
}

/// Fixture: a small mission as the domain call — [`small_gait_call`]'s gait stage, the star of
/// three on the paper triangle, `formation_evaluations` formation evaluations in one start.
pub fn small_mission_call(
    gait_evaluations: usize,
    formation_evaluations: usize,
    seed: u64,
) -> swarmgear_proto::convert::MissionCall {
    use swarmgear_optimizer::formation::Budget;
    use swarmgear_optimizer::mission::{MissionRequest, TunedFormation};
    let gait = small_gait_call(gait_evaluations, seed).request;
    let request = MissionRequest { gait, seed, ..MissionRequest::default() };
    let formation = TunedFormation {
        budget: Budget { max_evaluations: formation_evaluations, starts: 1, reference_evaluations: 0 },
        seed,
        ..TunedFormation::default()
    };
    swarmgear_proto::convert::MissionCall {
        request,
        formation,
        servo_limits: Default::default(),
        system_ids: vec![1, 2, 3],
        drone_limits: Default::default(),
    }
}

/// The `swarmgear` CLI binary, as `cargo test --workspace` builds it (see [`workspace_binary`]).
pub fn swarmgear_binary() -> io::Result<PathBuf> {
    workspace_binary("swarmgear")
}

/// A fresh channel to `server`.
pub async fn connect(server: &ServerProcess) -> tonic::transport::Channel {
    tonic::transport::Channel::from_shared(server.endpoint())
        .expect("valid URL")
        .connect()
        .await
        .expect("server reachable")
}

/// A `TuningService` client on a fresh connection to `server`.
pub async fn client(
    server: &ServerProcess,
) -> v1::tuning_service_client::TuningServiceClient<tonic::transport::Channel> {
    v1::tuning_service_client::TuningServiceClient::new(connect(server).await)
}

/// `a` equals `b` up to floating-point noise (1e-9 relative to the larger of them, or absolute
/// below 1): for figures computed twice, e.g. by the server and in process.
pub fn assert_close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs())), "{what}: {a} vs {b}");
}
