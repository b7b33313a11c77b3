//! `swarmgear studies list|show|compare|export|rm`: the recorded tuning studies, read from the
//! local study store (the default SQLite file, or `--store URL`) or, with `--server URL`, from a
//! server's `swarmgear.v1.StudyService`. Both answer in the store's records ([`Study`],
//! [`Trial`]), so one piece of code prints them whichever way they came.
//!
//! An unknown study is bad input (exit 2, "no study ID"), and so is removing a study that is
//! still queued or running.

mod export;
mod format;
mod local;
mod plot;
mod remote;

use std::collections::BTreeMap;
use std::path::PathBuf;

use clap::{Args, Subcommand};
use swarmgear_store::{
    ConvergencePoint, Page, PageRequest, Study, StudyFilter, StudyKind, StudyState, Trial, TrialPage,
};

use super::{CliError, GlobalArgs, Reporter};
use format::{study_json, table, trial_json, utc};

pub(super) use local::Recorder;

/// Most convergence points `show` and `compare` read (the latest are kept).
const CONVERGENCE_POINTS: usize = 256;

/// `studies` subcommands.
#[derive(Debug, Subcommand)]
pub enum StudiesCommand {
    /// Studies, newest first: name, kind, state, evaluations, best objective, created.
    List(ListArgs),
    /// One study: its fields, its convergence and its best trial's parameters and terms.
    Show(ShowArgs),
    /// Two studies side by side: best objectives, best parameters with deltas, which is better.
    Compare {
        /// The first study (`ID` or `studies/ID`).
        a: String,
        /// The second study.
        b: String,
    },
    /// Every trial of a study as CSV (one row per evaluation) or JSON (the study and its trials).
    Export(ExportArgs),
    /// Delete a finished study with its trials (a queued or running one is refused).
    Rm {
        /// The study (`ID` or `studies/ID`).
        id: String,
    },
}

/// `studies list` options.
#[derive(Debug, Clone, Args)]
pub struct ListArgs {
    /// Only this kind: formation, sweep, gait, mission or calibration.
    #[arg(long, value_name = "KIND")]
    pub kind: Option<String>,
    /// Only this state: queued, running, succeeded, failed or cancelled.
    #[arg(long, value_name = "STATE")]
    pub state: Option<String>,
    /// Only studies with this label (repeat for several; all must match).
    #[arg(long = "label", value_name = "KEY=VALUE")]
    pub labels: Vec<String>,
    /// At most this many studies.
    #[arg(long, default_value_t = 50)]
    pub limit: usize,
}

/// `studies show` options.
#[derive(Debug, Clone, Args)]
pub struct ShowArgs {
    /// The study (`ID` or `studies/ID`).
    pub id: String,
    /// Draw the convergence (best objective over evaluations) into this image (.png or .svg).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
}

/// `studies export` options: `ID --csv FILE` or `ID --json FILE` (`--json` is the global flag;
/// the file follows it).
#[derive(Debug, Clone, Args)]
pub struct ExportArgs {
    /// The study (`ID` or `studies/ID`).
    pub id: String,
    /// Write the trials as CSV: id, scope, phase, one column per parameter, objective, one column
    /// per objective term (`term.NAME`), state; one row per evaluation.
    #[arg(long, value_name = "FILE", conflicts_with = "file")]
    pub csv: Option<PathBuf>,
    /// With `--json`: write `{"study": …, "trials": […]}` to this file.
    #[arg(value_name = "FILE")]
    pub file: Option<PathBuf>,
}

/// Where the studies are read from.
#[derive(Debug)]
enum Backend {
    /// A study store opened in this process.
    Local(std::sync::Arc<dyn swarmgear_store::Store>),
    /// A server's StudyService.
    Remote(remote::Client),
}

/// A study with its best trial and convergence.
#[derive(Debug, Clone)]
struct Summary {
    study: Study,
    best: Option<Trial>,
    convergence: Vec<ConvergencePoint>,
}

impl Backend {
    async fn get(&mut self, id: &str) -> Result<Study, CliError> {
        match self {
            Self::Local(s) => s.get_study(id).await.map_err(|e| local::error(id, &e)),
            Self::Remote(c) => c.get(id).await,
        }
    }

    async fn list(&mut self, filter: &StudyFilter, page: &PageRequest) -> Result<Page<Study>, CliError> {
        match self {
            Self::Local(s) => s.list_studies(filter, page).await.map_err(|e| local::error("", &e)),
            Self::Remote(c) => c.list(filter, page).await,
        }
    }

    /// One page of the study's trials in evaluation order.
    async fn trials(&mut self, id: &str, page: &PageRequest) -> Result<TrialPage, CliError> {
        match self {
            Self::Local(s) => {
                s.list_trials(id, &Default::default(), page).await.map_err(|e| local::error(id, &e))
            }
            Self::Remote(c) => c.trials(id, page).await,
        }
    }

    async fn summary(&mut self, id: &str) -> Result<Summary, CliError> {
        match self {
            Self::Local(s) => {
                let err = |e| local::error(id, &e);
                let study = s.get_study(id).await.map_err(err)?;
                let best = s.best_trial(id).await.map_err(err)?;
                let convergence = s.convergence(id, CONVERGENCE_POINTS).await.map_err(err)?;
                Ok(Summary { study, best, convergence })
            }
            Self::Remote(c) => c.summary(id).await,
        }
    }

    async fn delete(&mut self, id: &str) -> Result<(), CliError> {
        let study = self.get(id).await?;
        if !study.state.is_done() {
            return Err(CliError::Usage(format!(
                "study {id} is {}: it can be removed once it has ended (cancel it first)",
                study.state.as_str()
            )));
        }
        match self {
            Self::Local(s) => s.delete_study(id).await.map_err(|e| local::error(id, &e)),
            Self::Remote(c) => c.delete(id).await,
        }
    }
}

/// Run a `studies` subcommand against the store or server `global` names.
pub(super) fn run(command: &StudiesCommand, global: &GlobalArgs, rep: Reporter) -> Result<(), CliError> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| {
        CliError::Model { context: "tokio runtime".into(), message: e.to_string(), bad_input: false }
    })?;
    rt.block_on(async {
        let mut backend = match &global.server {
            Some(url) => Backend::Remote(remote::Client::connect(url, global.token.as_deref()).await?),
            None => Backend::Local(local::open(global.store.as_deref()).await?),
        };
        match command {
            StudiesCommand::List(a) => list(&mut backend, a, rep).await,
            StudiesCommand::Show(a) => show(&mut backend, a, rep).await,
            StudiesCommand::Compare { a, b } => {
                compare(&mut backend, &parse_id(a)?, &parse_id(b)?, rep).await
            }
            StudiesCommand::Export(a) => export::run(&mut backend, a, rep).await,
            StudiesCommand::Rm { id } => {
                let id = parse_id(id)?;
                backend.delete(&id).await?;
                rep.say(format!("removed studies/{id}"));
                Ok(())
            }
        }
    })
}

/// The local store `url` names (default: the local SQLite file), as `studies` opens it.
pub(super) async fn open_store(
    url: Option<&str>,
) -> Result<std::sync::Arc<dyn swarmgear_store::Store>, CliError> {
    local::open(url).await
}

/// The id of `ID` or `studies/ID`.
fn parse_id(text: &str) -> Result<String, CliError> {
    let id = text.strip_prefix("studies/").unwrap_or(text);
    if id.is_empty() || id.len() > 64 || !id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-') {
        return Err(CliError::Usage(format!("{text:?} is not a study: expected ID or studies/ID")));
    }
    Ok(id.to_owned())
}

fn parse_kind(text: &str) -> Result<StudyKind, CliError> {
    StudyKind::parse(&text.to_ascii_lowercase()).map_err(|_| {
        CliError::Usage(format!("--kind {text}: expected formation, sweep, gait, mission or calibration"))
    })
}

fn parse_state(text: &str) -> Result<StudyState, CliError> {
    StudyState::parse(&text.to_ascii_lowercase()).map_err(|_| {
        CliError::Usage(format!("--state {text}: expected queued, running, succeeded, failed or cancelled"))
    })
}

async fn list(backend: &mut Backend, a: &ListArgs, rep: Reporter) -> Result<(), CliError> {
    let mut filter = StudyFilter {
        kind: a.kind.as_deref().map(parse_kind).transpose()?,
        state: a.state.as_deref().map(parse_state).transpose()?,
        labels: BTreeMap::new(),
    };
    for label in &a.labels {
        let (k, v) = label
            .split_once('=')
            .filter(|(k, _)| !k.is_empty())
            .ok_or_else(|| CliError::Usage(format!("--label {label:?}: expected KEY=VALUE")))?;
        filter.labels.insert(k.to_owned(), v.to_owned());
    }
    let mut studies = Vec::new();
    let mut token = String::new();
    while studies.len() < a.limit {
        let size = (a.limit - studies.len()).min(1000);
        let page = backend.list(&filter, &PageRequest { size, token }).await?;
        studies.extend(page.items);
        if page.next_token.is_empty() {
            break;
        }
        token = page.next_token;
    }
    studies.truncate(a.limit);
    rep.emit(&serde_json::Value::Array(studies.iter().map(study_json).collect()))?;
    let mut rows = vec![[
        "NAME".to_owned(),
        "KIND".into(),
        "STATE".into(),
        "EVALUATIONS".into(),
        "BEST OBJECTIVE".into(),
        "CREATED (UTC)".into(),
    ]];
    for s in &studies {
        rows.push([
            format!("studies/{}", s.id),
            s.kind.as_str().into(),
            s.state.as_str().into(),
            s.evaluations.to_string(),
            s.best_objective.map_or_else(|| "-".into(), |v| format!("{v:.6}")),
            utc(s.created_ms),
        ]);
    }
    rep.say(table(&rows));
    Ok(())
}

async fn show(backend: &mut Backend, a: &ShowArgs, rep: Reporter) -> Result<(), CliError> {
    let id = parse_id(&a.id)?;
    let s = backend.summary(&id).await?;
    if let Some(path) = &a.plot {
        plot::convergence(path, &s.convergence, &format!("studies/{id}: convergence"))?;
        rep.say(format!("wrote {}", path.display()));
    }
    rep.emit(&serde_json::json!({
        "study": study_json(&s.study),
        "convergence": s.convergence.iter().map(|p| serde_json::json!({
            "evaluation": p.evaluation, "best_objective": p.best_objective,
        })).collect::<Vec<_>>(),
        "best_trial": s.best.as_ref().map(trial_json),
    }))?;
    let st = &s.study;
    let mut rows = vec![
        ["name".to_owned(), format!("studies/{}", st.id)],
        ["display name".into(), st.display_name.clone()],
        ["kind".into(), st.kind.as_str().into()],
        ["state".into(), st.state.as_str().into()],
        ["stage".into(), st.stage.clone()],
        ["seed".into(), st.seed.to_string()],
        ["evaluations".into(), format!("{} (budget {})", st.evaluations, st.budget)],
        ["best objective".into(), st.best_objective.map_or_else(|| "-".into(), |v| v.to_string())],
        ["resumed".into(), st.resumed.to_string()],
        ["created".into(), utc(st.created_ms)],
        ["updated".into(), utc(st.updated_ms)],
    ];
    for (k, v) in &st.labels {
        rows.push([format!("label {k}"), v.clone()]);
    }
    if let Some(e) = &st.error {
        rows.push(["error".into(), format!("code {}: {}", e.code, e.message)]);
    }
    rep.say(table(&rows));
    rep.say("\nconvergence (evaluation: best objective)");
    for p in &s.convergence {
        rep.say(format!("  {:>8}  {}", p.evaluation, p.best_objective));
    }
    match &s.best {
        Some(t) => {
            rep.say(format!(
                "\nbest trial {} (scope {}, phase {}): objective {}",
                t.id, t.trial.scope, t.trial.phase, t.trial.objective
            ));
            rep.say("parameters");
            for (k, v) in &t.trial.params {
                rep.say(format!("  {k} = {v}"));
            }
            rep.say("terms");
            for (k, v) in &t.trial.terms {
                rep.say(format!("  {k} = {v}"));
            }
        }
        None => rep.say("\nno finite trial recorded"),
    }
    Ok(())
}

async fn compare(backend: &mut Backend, a: &str, b: &str, rep: Reporter) -> Result<(), CliError> {
    let sa = backend.summary(a).await?;
    let sb = backend.summary(b).await?;
    let c = swarmgear_store::compare::compare(sa.best.as_ref(), sb.best.as_ref());
    let (oa, ob) = c.objectives;
    let verdict = c.better.as_str();
    rep.emit(&serde_json::json!({
        "a": { "study": study_json(&sa.study), "best_trial": sa.best.as_ref().map(trial_json) },
        "b": { "study": study_json(&sb.study), "best_trial": sb.best.as_ref().map(trial_json) },
        "params": c.params.iter().map(|(n, x, y)| serde_json::json!({
            "name": n, "a": x, "b": y,
        })).collect::<Vec<_>>(),
        "best_objective_delta": c.delta,
        "better": verdict,
    }))?;
    let cell = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| v.to_string());
    let delta = |x: Option<f64>, y: Option<f64>| x.zip(y).map(|(x, y)| y - x);
    let mut rows = vec![
        ["".to_owned(), format!("a: studies/{a}"), format!("b: studies/{b}"), "b - a".into()],
        ["best objective".into(), cell(oa), cell(ob), cell(delta(oa, ob))],
        [
            "evaluations".into(),
            sa.study.evaluations.to_string(),
            sb.study.evaluations.to_string(),
            (i128::from(sb.study.evaluations) - i128::from(sa.study.evaluations)).to_string(),
        ],
    ];
    for (n, x, y) in &c.params {
        rows.push([n.clone(), cell(*x), cell(*y), cell(delta(*x, *y))]);
    }
    rep.say(table(&rows));
    rep.say(match verdict {
        "a" => format!("better: a (studies/{a}, lower best objective)"),
        "b" => format!("better: b (studies/{b}, lower best objective)"),
        "tie" => "better: tie (equal best objectives)".to_owned(),
        _ => "better: - (a study has no finite trial)".to_owned(),
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_accept_both_forms_and_refuse_others() {
        assert_eq!(parse_id("studies/0195abc").expect("name"), "0195abc");
        assert_eq!(parse_id("0195abc").expect("id"), "0195abc");
        for bad in ["", "studies/", "a/b", "studies/x y"] {
            assert_eq!(parse_id(bad).map_err(|e| e.exit_code()), Err(2), "{bad:?}");
        }
    }
}
