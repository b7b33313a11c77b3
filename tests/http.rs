//! One plain HTTP/1.1 request, for the tests of the dashboard's JSON API (the server's and the
//! `swarmgear dashboard` command's): what a browser or `curl` sends, with no client library in
//! between that could mend a malformed answer.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

/// `method path` to `addr` on a fresh connection, with a bearer `token` if given: the status
/// code and the body as JSON (a string when it is not JSON). Chunked bodies are reassembled.
pub fn request(addr: &str, method: &str, path: &str, token: Option<&str>) -> (u16, serde_json::Value) {
    let mut stream = TcpStream::connect(addr).expect("server reachable");
    stream.set_read_timeout(Some(Duration::from_secs(60))).expect("timeout set");
    let auth = token.map(|t| format!("Authorization: Bearer {t}\r\n")).unwrap_or_default();
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{auth}Content-Length: 0\r\nConnection: close\r\n\r\n"
    );
    stream.write_all(head.as_bytes()).expect("request sent");
    // The server closes after answering (Connection: close); a reset at that point may surface as
    // a read error after the whole response arrived, so what was read is what counts.
    let mut raw = Vec::new();
    let read = stream.read_to_end(&mut raw);
    assert!(raw.windows(4).any(|w| w == b"\r\n\r\n"), "no response to {method} {path}: {read:?}");
    let text = String::from_utf8_lossy(&raw);
    let (head, body) = text.split_once("\r\n\r\n").expect("a header block");
    let status: u16 = head.split(' ').nth(1).and_then(|s| s.parse().ok()).expect("a status line");
    let chunked = head.to_ascii_lowercase().contains("transfer-encoding: chunked");
    let body = if chunked { dechunk(body) } else { body.to_owned() };
    (status, serde_json::from_str(&body).unwrap_or(serde_json::Value::String(body)))
}

/// The payload of a chunked HTTP/1.1 body.
fn dechunk(mut body: &str) -> String {
    let mut out = String::new();
    while let Some((size, rest)) = body.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
        if n == 0 || rest.len() < n {
            break;
        }
        out.push_str(&rest[..n]);
        body = rest[n..].strip_prefix("\r\n").unwrap_or(&rest[n..]);
    }
    out
}
