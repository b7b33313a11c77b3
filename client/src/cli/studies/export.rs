//! `studies export ID --csv FILE | --json FILE`: every trial of a study, read page by page and
//! written as it comes, so a study of a million trials never has them all in memory.
//!
//! The CSV has one column per parameter and per objective term; their names are the union over
//! all trials (a failed trial has no terms, a sweep's candidates may differ), so a first pass
//! over the pages collects the names and a second writes the rows. A value a trial lacks is an
//! empty cell; a failed trial's objective (+∞) is written `inf`.

use std::io::Write;
use std::path::Path;

use swarmgear_store::{PageRequest, Trial};

use super::super::{CliError, Reporter};
use super::format::{study_json, trial_json};
use super::{Backend, ExportArgs, parse_id};
use crate::output::OutputError;

/// Trials per page read.
const PAGE: usize = 10_000;

pub(super) async fn run(backend: &mut Backend, a: &ExportArgs, rep: Reporter) -> Result<(), CliError> {
    let id = parse_id(&a.id)?;
    let study = backend.get(&id).await?;
    let (path, rows) = match (&a.csv, &a.file, rep.json) {
        (Some(path), None, false) => (path, csv(backend, &id, path).await?),
        (None, Some(path), true) => (path, json(backend, &id, &study_json(&study), path).await?),
        _ => return Err(CliError::Usage("studies export ID: give --csv FILE or --json FILE".into())),
    };
    if !rep.quiet {
        // On stderr: with --json, stdout is for JSON only.
        eprintln!("wrote {rows} trials of studies/{id} to {}", path.display());
    }
    Ok(())
}

/// Calls `each` on every trial of study `id`, in evaluation order, one page at a time.
async fn for_each_trial(
    backend: &mut Backend,
    id: &str,
    mut each: impl FnMut(&Trial) -> Result<(), CliError>,
) -> Result<u64, CliError> {
    let mut token = String::new();
    let mut count = 0;
    loop {
        let page = backend.trials(id, &PageRequest { size: PAGE, token }).await?;
        for t in &page.page.items {
            each(t)?;
            count += 1;
        }
        if page.page.next_token.is_empty() {
            return Ok(count);
        }
        token = page.page.next_token;
    }
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> CliError + '_ {
    move |e| OutputError::Io { path: path.to_owned(), source: e }.into()
}

fn create(path: &Path) -> Result<std::io::BufWriter<std::fs::File>, CliError> {
    std::fs::File::create(path).map(std::io::BufWriter::new).map_err(io_error(path))
}

/// Adds the names of `values` not yet in `names`, in the order first seen.
fn union(names: &mut Vec<String>, values: &[(String, f64)]) {
    for (n, _) in values {
        if !names.contains(n) {
            names.push(n.clone());
        }
    }
}

async fn csv(backend: &mut Backend, id: &str, path: &Path) -> Result<u64, CliError> {
    let (mut params, mut terms) = (Vec::new(), Vec::new());
    for_each_trial(backend, id, |t| {
        union(&mut params, &t.trial.params);
        union(&mut terms, &t.trial.terms);
        Ok(())
    })
    .await?;
    let mut w = csv::Writer::from_writer(create(path)?);
    let csv_err = |e: csv::Error| CliError::Model {
        context: path.display().to_string(),
        message: e.to_string(),
        bad_input: false,
    };
    let mut header = vec!["id".to_owned(), "scope".into(), "phase".into()];
    header.extend(params.iter().cloned());
    header.push("objective".into());
    header.extend(terms.iter().map(|t| format!("term.{t}")));
    header.push("state".into());
    w.write_record(&header).map_err(csv_err)?;
    let cell = |values: &[(String, f64)], name: &str| {
        values.iter().find(|v| v.0 == name).map_or_else(String::new, |v| v.1.to_string())
    };
    let rows = for_each_trial(backend, id, |t| {
        let mut row = vec![t.id.to_string(), t.trial.scope.to_string(), t.trial.phase.clone()];
        row.extend(params.iter().map(|p| cell(&t.trial.params, p)));
        row.push(t.trial.objective.to_string());
        row.extend(terms.iter().map(|n| cell(&t.trial.terms, n)));
        row.push(t.trial.state.as_str().to_owned());
        w.write_record(&row).map_err(csv_err)
    })
    .await?;
    w.flush().map_err(io_error(path))?;
    Ok(rows)
}

async fn json(
    backend: &mut Backend,
    id: &str,
    study: &serde_json::Value,
    path: &Path,
) -> Result<u64, CliError> {
    let mut w = create(path)?;
    let err = io_error(path);
    write!(w, "{{\"study\":{study},\"trials\":[").map_err(&err)?;
    let mut first = true;
    let rows = for_each_trial(backend, id, |t| {
        if !first {
            w.write_all(b",").map_err(&err)?;
        }
        first = false;
        write!(w, "{}", trial_json(t)).map_err(&err)
    })
    .await?;
    w.write_all(b"]}\n").and_then(|()| w.flush()).map_err(&err)?;
    Ok(rows)
}
