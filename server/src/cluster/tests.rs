//! What an attempt's result means for its unit (`disposition`): retried, recorded or requeued.

use super::*;

#[test]
fn a_panicking_unit_is_retried_until_its_last_attempt_then_fails_with_the_message() {
    let panic = || Err(Status::internal("a job panicked: index out of bounds"));
    let retry = disposition(panic(), false, false).expect_err("retried");
    assert!(retry.contains("to be retried") && retry.contains("index out of bounds"), "{retry}");
    match disposition(panic(), false, true) {
        Ok(UnitOutcome::Failed { code, message }) => {
            assert_eq!(code, Code::Internal as i32);
            assert!(message.contains("index out of bounds"), "{message}");
        }
        other => panic!("the last attempt records the failure, got {other:?}"),
    }
}

#[test]
fn a_stopping_replica_returns_the_unit_and_a_client_cancel_is_recorded() {
    for code in [Code::Cancelled, Code::ResourceExhausted, Code::Unavailable] {
        let why = disposition(Err(Status::new(code, "shutting down")), false, true).expect_err("requeued");
        assert!(why.contains("returned to the queue"), "{why}");
    }
    assert!(matches!(
        disposition(Err(Status::cancelled("the client cancelled")), true, false),
        Ok(UnitOutcome::Cancelled(m)) if m == "the client cancelled"
    ));
    let bad = disposition(Err(Status::invalid_argument("NaN gain")), false, false);
    assert!(matches!(bad, Ok(UnitOutcome::Failed { code, .. }) if code == Code::InvalidArgument as i32));
    assert!(
        matches!(disposition(Ok(vec![1, 2]), false, false), Ok(UnitOutcome::Succeeded(b)) if b == [1, 2])
    );
}
