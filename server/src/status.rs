//! Error statuses the server sends, kept small enough for every stock client: the message and
//! the rich details (`google.rpc.BadRequest`, `QuotaFailure`) travel in HTTP/2 trailers, and
//! grpcio refuses trailers over 8 KiB, so a client would see `INTERNAL` instead of the answer.
//! Every status built here stays under [`MAX_TRAILER_BYTES`]: the message is cut at
//! [`MAX_MESSAGE_BYTES`], each violation's text at [`MAX_VIOLATION_TEXT_BYTES`], at most
//! [`MAX_VIOLATIONS`] are listed and the list stops earlier when its text passes
//! [`MAX_DETAIL_TEXT_BYTES`], with a last entry saying how many more there were.

use swarmgear_proto::convert::ConvertError;
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

/// Budget of the trailers an error status may use, bytes (grpcio's default limit is 8 KiB).
pub const MAX_TRAILER_BYTES: usize = 8 * 1024;
/// Longest status message, bytes (it is sent twice: in `grpc-message` and inside the details).
pub const MAX_MESSAGE_BYTES: usize = 512;
/// Most violations listed in one status.
pub const MAX_VIOLATIONS: usize = 50;
/// Longest field path or description of one violation, bytes.
pub const MAX_VIOLATION_TEXT_BYTES: usize = 256;
/// Text of all listed violations together, bytes (base64 in the trailer makes it 4/3 larger).
pub const MAX_DETAIL_TEXT_BYTES: usize = 3 * 1024;

/// `text` cut to at most `max` bytes at a character boundary, with "…" when cut.
fn cut(text: &str, max: usize) -> String {
    if text.len() <= max {
        return text.to_owned();
    }
    let mut end = max.saturating_sub('…'.len_utf8());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}…", &text[..end])
}

/// A status message cut to [`MAX_MESSAGE_BYTES`].
pub fn cap_message(message: &str) -> String {
    cut(message, MAX_MESSAGE_BYTES)
}

/// The (subject, description) pairs that fit, and how many were left out.
fn fitting(items: &[(String, String)]) -> (Vec<(String, String)>, usize) {
    let mut kept = Vec::new();
    let mut used = 0;
    for (subject, description) in items.iter().take(MAX_VIOLATIONS) {
        let s = cut(subject, MAX_VIOLATION_TEXT_BYTES);
        let d = cut(description, MAX_VIOLATION_TEXT_BYTES);
        if used + s.len() + d.len() > MAX_DETAIL_TEXT_BYTES {
            break;
        }
        used += s.len() + d.len();
        kept.push((s, d));
    }
    let left = items.len() - kept.len();
    (kept, left)
}

/// A `QuotaFailure` of the violations that fit, plus one saying how many more there were.
pub fn capped_quota_failure(items: &[(String, String)]) -> ErrorDetails {
    let (kept, left) = fitting(items);
    let mut details = ErrorDetails::new();
    for (s, d) in kept {
        details.add_quota_failure_violation(s, d);
    }
    if left > 0 {
        details.add_quota_failure_violation("more", format!("{left} more limits exceeded"));
    }
    details
}

/// `INVALID_ARGUMENT` with a `BadRequest` of the violations that fit, plus one saying how many
/// more there were.
pub fn invalid_fields(items: &[(String, String)]) -> Status {
    let (kept, left) = fitting(items);
    let summary = match kept.first() {
        Some((f, d)) if left == 0 && kept.len() == 1 => format!("invalid request: {f}: {d}"),
        Some((f, d)) => format!("invalid request: {f}: {d}; and {} more", kept.len() - 1 + left),
        None => "invalid request".to_owned(),
    };
    let mut details = ErrorDetails::new();
    for (f, d) in kept {
        details.add_bad_request_violation(f, d);
    }
    if left > 0 {
        details.add_bad_request_violation("", format!("{left} more violations not listed"));
    }
    Status::with_error_details(Code::InvalidArgument, cap_message(&summary), details)
}

/// A bad field as `INVALID_ARGUMENT` with a `google.rpc.BadRequest` naming it.
pub fn invalid(field: &str, description: &str) -> Status {
    invalid_fields(&[(field.to_owned(), description.to_owned())])
}

/// A conversion error as a status: bad fields are `INVALID_ARGUMENT` with field violations; a
/// well-formed feature this server does not run is `UNIMPLEMENTED`, naming the field.
pub fn convert_status(e: &ConvertError) -> Status {
    match e {
        ConvertError::Unsupported { .. } => Status::unimplemented(cap_message(&e.to_string())),
        _ => invalid(e.field(), &e.description()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bytes an error status puts in the trailers: `grpc-status`, `grpc-message` (percent-
    /// encoded) and `grpc-status-details-bin` (base64), as tonic writes them.
    fn trailer_bytes(status: &Status) -> usize {
        let mut headers = tonic::codegen::http::HeaderMap::new();
        status.clone().add_header(&mut headers).expect("headers");
        headers.iter().map(|(k, v)| k.as_str().len() + v.len()).sum()
    }

    #[test]
    fn many_long_violations_stay_under_the_trailer_limit() {
        let items: Vec<(String, String)> = (0..500_000)
            .map(|k| (format!("logs[{k}].setpoints.times_s"), "é".repeat(400)))
            .take(1000)
            .collect();
        let status = invalid_fields(&items);
        assert!(trailer_bytes(&status) <= MAX_TRAILER_BYTES, "{} bytes", trailer_bytes(&status));
        let bad = status.get_details_bad_request().expect("details");
        let listed = bad.field_violations.len() - 1;
        assert!((1..=MAX_VIOLATIONS).contains(&listed), "{listed}");
        let last = bad.field_violations.last().expect("a last entry");
        assert_eq!(last.description, format!("{} more violations not listed", 1000 - listed));
    }

    #[test]
    fn a_long_message_is_cut_at_a_character_boundary() {
        let text = "ü".repeat(1000);
        let cut = cap_message(&text);
        assert!(cut.len() <= MAX_MESSAGE_BYTES && cut.ends_with('…'), "{}", cut.len());
        let status = invalid("leader", &"x".repeat(100_000));
        assert!(trailer_bytes(&status) <= MAX_TRAILER_BYTES);
    }

    #[test]
    fn fifty_limits_at_most() {
        let items: Vec<(String, String)> = (0..80).map(|k| (format!("l{k}"), "d".into())).collect();
        let details = capped_quota_failure(&items);
        let status = Status::with_error_details(Code::ResourceExhausted, "over", details);
        let quota = status.get_details_quota_failure().expect("quota");
        assert_eq!(quota.violations.len(), MAX_VIOLATIONS + 1);
        assert_eq!(quota.violations[MAX_VIOLATIONS].description, "30 more limits exceeded");
    }
}
