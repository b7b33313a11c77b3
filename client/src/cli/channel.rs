//! The CLI's connection to `--server`: one URL connects at once (an unreachable server is an
//! error before any request is built); several, comma-separated (`--server
//! http://a:50051,http://b:50051`), make one tonic channel balanced over the ones that accept a
//! connection, so a planner sees replicas sharing one store as one service. The CLI's commands
//! are short: a replica that dies during one fails the calls routed to it (UNAVAILABLE), and the
//! next command leaves it out.

use tonic::transport::{Channel, Endpoint};

use super::CliError;

/// A channel to the `--server` value `urls`.
pub async fn connect(urls: &str) -> Result<Channel, CliError> {
    let endpoints = urls
        .split(',')
        .map(str::trim)
        .filter(|u| !u.is_empty())
        .map(|url| {
            Endpoint::from_shared(url.to_owned()).map_err(|e| CliError::Usage(format!("--server {url}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    if let [one] = endpoints.as_slice() {
        return one.connect().await.map_err(|e| unreachable(urls, &e.to_string()));
    }
    // tonic's balanced channel connects lazily and routes calls to an endpoint whose connection
    // failed as well (they fail UNAVAILABLE), so the replicas are probed first and only the
    // ones that answer are balanced over.
    let mut probes = tokio::task::JoinSet::new();
    for (i, e) in endpoints.into_iter().enumerate() {
        let e = e.connect_timeout(PROBE_TIMEOUT);
        probes.spawn(async move {
            (i, e.connect().await.map(|_| e.clone()).map_err(|err| format!("{}: {err}", e.uri())))
        });
    }
    let mut answers = probes.join_all().await;
    answers.sort_by_key(|(i, _)| *i);
    let (mut up, mut down) = (Vec::new(), Vec::new());
    for (_, answer) in answers {
        match answer {
            Ok(e) => up.push(e),
            Err(e) => down.push(e),
        }
    }
    if up.is_empty() {
        return Err(unreachable(urls, &down.join("; ")));
    }
    if !down.is_empty() {
        tracing::warn!(unreachable = %down.join("; "), "some --server replicas do not answer; using the others");
    }
    Ok(Channel::balance_list(up.into_iter()))
}

/// How long a replica of a `--server` list may take to accept a connection.
const PROBE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(3);

fn unreachable(urls: &str, message: &str) -> CliError {
    CliError::Model {
        context: format!("connecting to {urls}"),
        message: message.to_owned(),
        bad_input: false,
    }
}
