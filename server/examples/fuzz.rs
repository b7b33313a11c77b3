//! The fuzz harness: runs `FUZZ_INPUTS` structure-aware inputs (default 1 000 000 in release,
//! 10 000 in debug) of seed `FUZZ_SEED` (default 1) through every `TuningService` handler
//! in-process and prints the count, time, inputs/s, the answers by status code and every finding
//! (panic, INTERNAL, hang, overrun, abort), each saved as `<Method>-<kind>-<seed>-<index>.bin`
//! under `FUZZ_FOUND_DIR` (default `server/fuzz/found`).
//!
//! `cargo run --release -p swarmgear-server --example fuzz`. The inputs run in a worker process
//! under a memory cap (`FUZZ_MEMORY_MB`, default 4096) so that an allocation the server should
//! have refused aborts the worker, not the machine: the supervisor records the input that was
//! running and restarts the worker after it. Other settings: `FUZZ_DEADLINE_MS` (each call's
//! deadline, default 5), `FUZZ_SLACK_MS` (how late an answer, or how long work after it, is a
//! finding; default 1000), `FUZZ_HANG_S` (a worker silent this long is killed, default 60),
//! `FUZZ_MAX_SECONDS` (stop after this long and report the inputs run so far; default none).
//!
//! `fuzz FILE.bin…` instead prints each corpus file's decoded request and what the handler
//! answers now (with a 1 s deadline); `FUZZ_SAVE=KIND:SEED:INDEX,…` saves those inputs to
//! `FUZZ_FOUND_DIR` without running anything (to record findings of the CI slice).

#[allow(dead_code)] // shared with the tests, which use other parts
#[path = "../fuzz/drive.rs"]
mod drive;
#[allow(dead_code)]
#[path = "../fuzz/generate.rs"]
mod generate;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use drive::{Driver, Outcome, fuzz_limits};
use generate::Schema;

fn setting(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn main() -> anyhow::Result<()> {
    if std::env::var_os("FUZZ_WORKER").is_some() {
        return worker();
    }
    if let Ok(list) = std::env::var("FUZZ_SAVE") {
        let schema = Schema::new();
        for item in list.split(',') {
            let parts: Vec<&str> = item.split(':').collect();
            let [kind, seed, index] = parts[..] else {
                anyhow::bail!("FUZZ_SAVE item {item:?} is not KIND:SEED:INDEX")
            };
            println!("{}", save(&schema, &found_dir(), seed.parse()?, index.parse()?, kind, "saved")?);
        }
        return Ok(());
    }
    let files: Vec<PathBuf> =
        std::env::args_os().skip(1).filter(|a| a != "--bench").map(PathBuf::from).collect();
    if !files.is_empty() {
        return show(&files);
    }
    supervisor()
}

/// Prints each file's request and the handler's answer now.
fn show(files: &[PathBuf]) -> anyhow::Result<()> {
    let driver = Driver::new(fuzz_limits(), Duration::from_secs(1), Duration::from_secs(1));
    let runtime = drive::runtime()?;
    for file in files {
        let dir = file.parent().unwrap_or(std::path::Path::new("."));
        let name = file.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let Some((_, input)) = drive::read_corpus(dir)?.into_iter().find(|(n, _)| n == name) else {
            anyhow::bail!("{} is not a corpus file (<Method>-….bin)", file.display());
        };
        println!(
            "== {name}: {} {} bytes\n{}",
            input.method.name(),
            input.bytes.len(),
            drive::describe(&input)
        );
        let started = Instant::now();
        let outcome = runtime.block_on(driver.run(&input));
        println!("-> {outcome:?} after {:.3} s", started.elapsed().as_secs_f64());
    }
    Ok(())
}

/// Runs inputs `[FUZZ_FROM, FUZZ_TO)`, printing `at I` before each and `out I CODE` or
/// `finding I KIND DETAIL` after it, then `done`.
fn worker() -> anyhow::Result<()> {
    let (from, to, seed) = (setting("FUZZ_FROM", 0), setting("FUZZ_TO", 0), setting("FUZZ_SEED", 1));
    let deadline = Duration::from_millis(setting("FUZZ_DEADLINE_MS", 5));
    let slack = Duration::from_millis(setting("FUZZ_SLACK_MS", 1000));
    let schema = Schema::new();
    let driver = Driver::new(fuzz_limits(), deadline, slack);
    let mut out = std::io::stdout().lock();
    drive::runtime()?.block_on(async {
        for index in from..to {
            writeln!(out, "at {index}")?;
            out.flush()?;
            let input = schema.input(seed, index);
            match driver.run(&input).await {
                Outcome::Finding(f) => writeln!(out, "finding {index} {} {f:?}", f.kind())?,
                Outcome::Answered(code) => writeln!(out, "out {index} {code:?}")?,
                other => writeln!(out, "out {index} {other:?}")?,
            }
        }
        writeln!(out, "done")?;
        out.flush()?;
        anyhow::Ok(())
    })
}

/// Starts workers until every input ran, restarting after an abort or a hang.
fn supervisor() -> anyhow::Result<()> {
    let default_inputs = if cfg!(debug_assertions) { 10_000 } else { 1_000_000 };
    let inputs = setting("FUZZ_INPUTS", default_inputs);
    let seed = setting("FUZZ_SEED", 1);
    let memory_mb = setting("FUZZ_MEMORY_MB", 4096);
    let hang = Duration::from_secs(setting("FUZZ_HANG_S", 60));
    let max_time = Duration::from_secs(setting("FUZZ_MAX_SECONDS", u64::MAX / 4));
    let found_dir = found_dir();
    let schema = Schema::new();
    let exe = std::env::current_exe()?;
    let started = Instant::now();
    let mut outcomes: BTreeMap<String, u64> = BTreeMap::new();
    let mut findings: Vec<String> = Vec::new();
    let mut next = 0u64;
    let mut ran = 0u64;
    let mut stopped_early = false;
    while next < inputs && !stopped_early {
        // `ulimit -v` caps the worker's address space: a huge allocation fails (and aborts the
        // worker) instead of taking the shared machine's memory.
        let mut child = Command::new("sh")
            .arg("-c")
            .arg(format!("ulimit -v {} && exec \"$0\"", memory_mb * 1024))
            .arg(&exe)
            .env("FUZZ_WORKER", "1")
            .env("FUZZ_FROM", next.to_string())
            .env("FUZZ_TO", inputs.to_string())
            .env("FUZZ_SEED", seed.to_string())
            .env("RUST_LOG", "off")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()?;
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut current = None;
        let mut done = false;
        loop {
            match rx.recv_timeout(hang) {
                Ok(Ok(line)) => {
                    let mut parts = line.splitn(4, ' ');
                    match (parts.next(), parts.next(), parts.next(), parts.next()) {
                        (Some("at"), Some(i), _, _) => current = i.parse::<u64>().ok(),
                        (Some("out"), Some(i), Some(code), _) => {
                            *outcomes.entry(code.to_owned()).or_default() += 1;
                            current = None;
                            ran += 1;
                            if ran.is_multiple_of(100_000) {
                                eprintln!(
                                    "fuzz: {ran} inputs after {:.0} s (at input {i})",
                                    started.elapsed().as_secs_f64()
                                );
                            }
                            if started.elapsed() > max_time {
                                let _ = child.kill();
                                stopped_early = true;
                                break;
                            }
                        }
                        (Some("finding"), Some(i), Some(kind), detail) => {
                            let index: u64 = i.parse()?;
                            findings.push(save(
                                &schema,
                                &found_dir,
                                seed,
                                index,
                                kind,
                                detail.unwrap_or(""),
                            )?);
                            *outcomes.entry(format!("finding:{kind}")).or_default() += 1;
                            current = None;
                            ran += 1;
                        }
                        (Some("done"), ..) => {
                            done = true;
                            break;
                        }
                        _ => {}
                    }
                }
                Ok(Err(_)) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    let _ = child.kill();
                    if let Some(index) = current {
                        findings.push(save(&schema, &found_dir, seed, index, "hang", "worker silent")?);
                        *outcomes.entry("finding:hang".into()).or_default() += 1;
                        ran += 1;
                    }
                    break;
                }
            }
        }
        let status = child.wait()?;
        if done || stopped_early {
            break;
        }
        match current {
            Some(index) => {
                if !findings.iter().any(|f| f.contains(&format!("-{seed}-{index}."))) {
                    let detail = format!("worker ended: {status}");
                    findings.push(save(&schema, &found_dir, seed, index, "abort", &detail)?);
                    *outcomes.entry("finding:abort".into()).or_default() += 1;
                    ran += 1;
                }
                next = index + 1;
            }
            None => anyhow::bail!("the worker ended between inputs ({status}); cannot tell which input"),
        }
        eprintln!("fuzz: worker restarted at input {next} after {status}");
    }
    let wall = started.elapsed();
    let cut = if stopped_early {
        format!(" (stopped after FUZZ_MAX_SECONDS; {inputs} asked)")
    } else {
        String::new()
    };
    println!(
        "fuzz: {ran} inputs (seed {seed}){cut} in {:.1} s, {:.0} inputs/s, {} findings, load average {}",
        wall.as_secs_f64(),
        ran as f64 / wall.as_secs_f64(),
        findings.len(),
        std::fs::read_to_string("/proc/loadavg").unwrap_or_default().split_whitespace().next().unwrap_or("?"),
    );
    for (outcome, n) in &outcomes {
        println!("  {outcome}: {n}");
    }
    for f in &findings {
        println!("  finding: {f}");
    }
    Ok(())
}

fn found_dir() -> PathBuf {
    std::env::var_os("FUZZ_FOUND_DIR")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/found"), PathBuf::from)
}

/// Saves input `index` as a corpus file; returns a one-line description.
fn save(
    schema: &Schema,
    dir: &std::path::Path,
    seed: u64,
    index: u64,
    kind: &str,
    detail: &str,
) -> anyhow::Result<String> {
    let input = schema.input(seed, index);
    std::fs::create_dir_all(dir)?;
    let name = format!("{}-{kind}-{seed}-{index}.bin", input.method.name());
    std::fs::write(dir.join(&name), &input.bytes)?;
    let mut detail = detail.to_owned();
    detail.truncate(300);
    Ok(format!("{name} ({} bytes): {detail}", input.bytes.len()))
}
