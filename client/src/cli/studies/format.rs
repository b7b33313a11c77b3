//! How `studies` prints: studies and trials as JSON, rows as aligned columns, times in UTC.

use swarmgear_store::{Study, Trial};

pub(super) fn study_json(s: &Study) -> serde_json::Value {
    serde_json::json!({
        "name": format!("studies/{}", s.id),
        "display_name": s.display_name,
        "kind": s.kind.as_str(),
        "state": s.state.as_str(),
        "labels": s.labels,
        "seed": s.seed,
        "stage": s.stage,
        "budget": s.budget,
        "evaluations": s.evaluations,
        "best_objective": s.best_objective,
        "resumed": s.resumed,
        "created_ms": s.created_ms,
        "updated_ms": s.updated_ms,
        "error": s.error.as_ref().map(|e| serde_json::json!({ "code": e.code, "message": e.message })),
    })
}

/// A trial as JSON; a non-finite objective (a failed trial's +∞) becomes `null`.
pub(super) fn trial_json(t: &Trial) -> serde_json::Value {
    let named = |v: &[(String, f64)]| {
        v.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>()
    };
    serde_json::json!({
        "id": t.id,
        "scope": t.trial.scope,
        "phase": t.trial.phase,
        "params": named(&t.trial.params),
        "objective": t.trial.objective.is_finite().then_some(t.trial.objective),
        "terms": named(&t.trial.terms),
        "state": t.trial.state.as_str(),
        "created_ms": t.created_ms,
    })
}

/// Rows as left-aligned columns two spaces apart.
pub(super) fn table<const N: usize>(rows: &[[String; N]]) -> String {
    let mut widths = [0; N];
    for row in rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let lines: Vec<String> = rows
        .iter()
        .map(|row| {
            let cells: Vec<String> = row.iter().zip(widths).map(|(c, w)| format!("{c:<w$}")).collect();
            cells.join("  ").trim_end().to_owned()
        })
        .collect();
    lines.join("\n")
}

/// Milliseconds since the Unix epoch as `YYYY-MM-DD HH:MM:SS` (UTC).
pub(super) fn utc(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil from days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_matches_known_dates() {
        assert_eq!(utc(0), "1970-01-01 00:00:00");
        // 2024-02-29 12:34:56 UTC (a leap day), from `date -u -d @1709210096`.
        assert_eq!(utc(1_709_210_096_000), "2024-02-29 12:34:56");
        assert_eq!(utc(951_782_400_000), "2000-02-29 00:00:00");
    }

    #[test]
    fn columns_align_and_trailing_space_is_trimmed() {
        let rows = [["a".to_owned(), "long".into()], ["wider".into(), "x".into()]];
        assert_eq!(table(&rows), "a      long\nwider  x");
    }
}
