//! Trials: batches and their ids, bit-exact values, listings and the convergence curve against
//! brute force in Rust, and the upgrade from the previous schema, on both backends.

use swarmgear_store::{
    ConvergencePoint, NewTrial, PageRequest, Store, StoreError, StudyFilter, StudyKind, Trial, TrialFilter,
    TrialOrder, TrialState,
};

use crate::support::*;

crate::both!(
    append_batches,
    bit_exact_round_trip,
    list_trials,
    convergence_and_best,
    objectives_and_trials_by_id,
    upgrade_from_0001
);

async fn append_batches(store: &dyn Store, t: &Target) {
    store.create_study(new_study("s", "", StudyKind::Formation, &[])).await.unwrap();
    let mut rng = Rng(11);
    let mut all: Vec<NewTrial> = Vec::new();
    let mut best: Option<f64> = None;
    // 1200 crosses a multi-row INSERT chunk; a batch of only failed trials leaves the best
    for (n, stage) in [(3, "gait"), (1200, "formation"), (1, "formation"), (4, "formation")] {
        let mut batch = trials(&mut rng, n);
        if n == 4 {
            batch.iter_mut().for_each(|t| t.objective = f64::INFINITY);
        }
        for t in &batch {
            if t.objective.is_finite() && best.is_none_or(|b| t.objective < b) {
                best = Some(t.objective);
            }
        }
        all.extend(batch.iter().cloned());
        let cp = store.append_trials("s", stage, &batch).await.unwrap();
        assert_eq!((cp.evaluations, cp.best_objective), (all.len() as u64, best));
        let s = store.get_study("s").await.unwrap();
        assert_eq!((s.evaluations, s.best_objective, s.stage.as_str()), (all.len() as u64, best, stage));
        assert_eq!(s.updated_ms, cp.at_ms);
    }
    assert_eq!(t.raw.count("SELECT COUNT(*) FROM checkpoints WHERE study_id = $1", "s").await, 4);
    let stored = store.all_trials("s").await.unwrap();
    assert_eq!(stored.len(), all.len());
    for (i, (got, sent)) in stored.iter().zip(&all).enumerate() {
        assert_eq!(got.id, i as u64 + 1, "ids continue the log");
        assert_eq!(&got.trial, sent);
    }
    let nan = NewTrial { objective: f64::NAN, ..all[0].clone() };
    assert!(matches!(
        store.append_trials("s", "x", &[all[0].clone(), nan]).await,
        Err(StoreError::Invalid(_))
    ));
    assert_eq!(store.get_study("s").await.unwrap().evaluations, all.len() as u64, "nothing written");
    assert!(matches!(store.append_trials("nope", "x", &all[..1]).await, Err(StoreError::NotFound(_))));
    assert!(matches!(store.all_trials("nope").await, Err(StoreError::NotFound(_))));
}

async fn bit_exact_round_trip(store: &dyn Store, _t: &Target) {
    store.create_study(new_study("s", "", StudyKind::Calibration, &[])).await.unwrap();
    let awkward =
        [1.0 / 3.0, 1e-308, 0.1 + 0.2, -0.0, 5e-324, -1.7976931348623157e308, 2.0f64.powi(-1074) * 3.0];
    let sent: Vec<NewTrial> = awkward
        .iter()
        .map(|&v| NewTrial {
            scope: u32::MAX,
            phase: "search:0".into(),
            params: vec![
                ("mass_kg".into(), v),
                ("damping_n_s_m".into(), -v),
                ("stiffness_n_m".into(), v * 7.0),
            ],
            objective: v,
            terms: vec![
                ("tracking".into(), v),
                ("inf".into(), f64::INFINITY),
                ("-inf".into(), f64::NEG_INFINITY),
            ],
            state: TrialState::Complete,
        })
        .chain([NewTrial { objective: f64::INFINITY, state: TrialState::Failed, ..blank_trial() }])
        .collect();
    store.append_trials("s", "calibration", &sent).await.unwrap();
    let bits =
        |pairs: &[(String, f64)]| pairs.iter().map(|(n, v)| (n.clone(), v.to_bits())).collect::<Vec<_>>();
    let got = store.all_trials("s").await.unwrap();
    for (got, sent) in got.iter().zip(&sent) {
        assert_eq!(got.trial.objective.to_bits(), sent.objective.to_bits(), "{:e}", sent.objective);
        assert_eq!(bits(&got.trial.params), bits(&sent.params));
        assert_eq!(bits(&got.trial.terms), bits(&sent.terms));
        assert_eq!(got.trial.scope, sent.scope);
    }
    let best = store.get_study("s").await.unwrap().best_objective.unwrap();
    assert_eq!(best.to_bits(), (-1.7976931348623157e308f64).to_bits());
    // the seed's top bit survives the signed column
    assert_eq!(store.get_study("s").await.unwrap().seed, u64::MAX - 7);
}

fn blank_trial() -> NewTrial {
    NewTrial {
        scope: 0,
        phase: String::new(),
        params: vec![],
        objective: 0.0,
        terms: vec![],
        state: TrialState::Complete,
    }
}

fn matches(filter: &TrialFilter, t: &Trial) -> bool {
    filter.state.is_none_or(|s| t.trial.state == s)
        && filter.min_objective.is_none_or(|m| t.trial.objective >= m)
        && filter.max_objective.is_none_or(|m| t.trial.objective <= m)
        && filter.scope.is_none_or(|s| t.trial.scope == s)
        && t.trial.phase.starts_with(&filter.phase_prefix)
}

async fn list_trials(store: &dyn Store, _t: &Target) {
    store.create_study(new_study("s", "", StudyKind::Sweep, &[])).await.unwrap();
    store.create_study(new_study("other", "", StudyKind::Sweep, &[])).await.unwrap();
    let mut rng = Rng(5);
    for _ in 0..3 {
        store.append_trials("s", "sweep", &trials(&mut rng, 500)).await.unwrap();
    }
    store.append_trials("other", "sweep", &trials(&mut rng, 50)).await.unwrap();
    let all = store.all_trials("s").await.unwrap();
    let filters = [
        TrialFilter::default(),
        TrialFilter { state: Some(TrialState::Failed), ..Default::default() },
        TrialFilter { min_objective: Some(0.5), max_objective: Some(4.0), ..Default::default() },
        TrialFilter { max_objective: Some(0.5), ..Default::default() },
        TrialFilter { scope: Some(2), phase_prefix: "search".into(), ..Default::default() },
        TrialFilter { phase_prefix: "search_".into(), ..Default::default() },
        TrialFilter {
            phase_prefix: "search%".into(),
            state: Some(TrialState::Complete),
            ..Default::default()
        },
        TrialFilter { phase_prefix: "Search".into(), ..Default::default() },
        TrialFilter { phase_prefix: "nothing".into(), ..Default::default() },
    ];
    for base in &filters {
        for order in [TrialOrder::Id, TrialOrder::Objective] {
            let filter = TrialFilter { order, ..base.clone() };
            let mut brute: Vec<&Trial> = all.iter().filter(|t| matches(&filter, t)).collect();
            if order == TrialOrder::Objective {
                brute.sort_by(|a, b| a.trial.objective.total_cmp(&b.trial.objective).then(a.id.cmp(&b.id)));
            }
            let brute: Vec<u64> = brute.iter().map(|t| t.id).collect();
            for size in [7, 0, 2000] {
                let (mut got, mut token) = (Vec::new(), String::new());
                loop {
                    let page = store
                        .list_trials("s", &filter, &PageRequest { size, token: token.clone() })
                        .await
                        .unwrap();
                    assert_eq!(page.total, brute.len() as u64, "{filter:?}");
                    assert!(page.page.items.len() <= if size == 0 { 100 } else { size });
                    for item in &page.page.items {
                        assert_eq!(item, &all[item.id as usize - 1], "a listed trial is the stored trial");
                    }
                    got.extend(page.page.items.iter().map(|t| t.id));
                    if page.page.next_token.is_empty() {
                        break;
                    }
                    token = page.page.next_token;
                }
                assert_eq!(got, brute, "{filter:?} in pages of {size}");
            }
        }
    }
    let by_objective = TrialFilter { order: TrialOrder::Objective, ..Default::default() };
    let first =
        store.list_trials("s", &by_objective, &PageRequest { size: 5, token: String::new() }).await.unwrap();
    for (filter, token) in [
        (&by_objective, "i1.3"),
        (&TrialFilter::default(), first.page.next_token.as_str()),
        (&by_objective, "o1.zz.1"),
    ] {
        let got = store.list_trials("s", filter, &PageRequest { size: 5, token: token.into() }).await;
        assert!(matches!(got, Err(StoreError::Invalid(_))), "{token}");
    }
    let nan = TrialFilter { min_objective: Some(f64::NAN), ..Default::default() };
    assert!(matches!(
        store.list_trials("s", &nan, &PageRequest::default()).await,
        Err(StoreError::Invalid(_))
    ));
    assert!(matches!(
        store.list_trials("nope", &by_objective, &PageRequest::default()).await,
        Err(StoreError::NotFound(_))
    ));
}

async fn convergence_and_best(store: &dyn Store, _t: &Target) {
    store.create_study(new_study("s", "", StudyKind::Gait, &[])).await.unwrap();
    store.create_study(new_study("empty", "", StudyKind::Gait, &[])).await.unwrap();
    assert_eq!(store.best_trial("empty").await.unwrap(), None);
    assert_eq!(store.convergence("empty", 10).await.unwrap(), vec![]);
    let mut rng = Rng(13);
    let mut batch = trials(&mut rng, 2000);
    batch[0].objective = f64::INFINITY; // a failed first trial does not start the curve
    batch[0].state = TrialState::Failed;
    store.append_trials("s", "gait", &batch[..700]).await.unwrap();
    store.append_trials("s", "gait", &batch[700..]).await.unwrap();
    let mut curve = Vec::new();
    let mut best = f64::INFINITY;
    for (i, t) in batch.iter().enumerate() {
        if t.objective.is_finite() && t.objective < best {
            best = t.objective;
            curve.push(ConvergencePoint { evaluation: i as u64 + 1, best_objective: best });
        }
    }
    assert!(curve.len() > 3 && curve[0].evaluation == 2);
    assert_eq!(store.convergence("s", 1000).await.unwrap(), curve);
    assert_eq!(store.convergence("s", 3).await.unwrap(), curve[curve.len() - 3..]);
    let (i, best_trial) = batch
        .iter()
        .enumerate()
        .filter(|(_, t)| t.objective.is_finite())
        .min_by(|a, b| a.1.objective.total_cmp(&b.1.objective).then(a.0.cmp(&b.0)))
        .unwrap();
    let got = store.best_trial("s").await.unwrap().unwrap();
    assert_eq!((got.id, &got.trial), (i as u64 + 1, best_trial));
    assert!(matches!(store.convergence("nope", 3).await, Err(StoreError::NotFound(_))));
    assert!(matches!(store.best_trial("nope").await, Err(StoreError::NotFound(_))));
}

/// The objective column after a cursor and trials fetched by id equal the full log's.
async fn objectives_and_trials_by_id(store: &dyn Store, _t: &Target) {
    store.create_study(new_study("s", "", StudyKind::Formation, &[])).await.unwrap();
    let mut rng = Rng(29);
    let mut batch = trials(&mut rng, 1300);
    batch[5].objective = f64::INFINITY;
    batch[5].state = TrialState::Failed;
    store.append_trials("s", "formation", &batch).await.unwrap();
    let all = store.all_trials("s").await.unwrap();
    let objectives = store.trial_objectives("s", 0).await.unwrap();
    let expected: Vec<(u64, f64)> = all.iter().map(|t| (t.id, t.trial.objective)).collect();
    assert_eq!(objectives.len(), 1300);
    assert!(objectives.iter().zip(&expected).all(|(a, b)| a.0 == b.0 && a.1.to_bits() == b.1.to_bits()));
    assert_eq!(store.trial_objectives("s", 1000).await.unwrap(), expected[1000..]);
    assert_eq!(store.trial_objectives("s", 1300).await.unwrap(), vec![]);
    // More ids than one chunk, out of order, with one the study does not have.
    let mut ids: Vec<u64> = (1..=1300).filter(|i| i % 2 == 1).rev().collect();
    ids.push(99_999);
    let picked = store.trials_by_id("s", &ids).await.unwrap();
    let want: Vec<&Trial> = all.iter().filter(|t| t.id % 2 == 1).collect();
    assert_eq!(picked.iter().collect::<Vec<_>>(), want);
    assert_eq!(store.trials_by_id("s", &[]).await.unwrap(), vec![]);
    assert!(matches!(store.trial_objectives("nope", 0).await, Err(StoreError::NotFound(_))));
    assert!(matches!(store.trials_by_id("nope", &[1]).await, Err(StoreError::NotFound(_))));
}

/// A database at schema 0001 with data written the way the previous release wrote it, opened
/// by this build (which runs 0002): the data is intact and usable.
async fn upgrade_from_0001(_store: &dyn Store, _t: &Target) {
    let Some(old) = target_ungated(_t.backend).await else { return };
    old.raw.migrate_to(1).await;
    let sql = [
        "INSERT INTO studies (id, request_id, display_name, kind, labels, state, seed, stage, budget, evaluations, \
         best_objective, resumed, cancel_requested, created_ms, updated_ms, request) VALUES \
         ('old', 'r-old', 'old study', 'gait', '{\"site\":\"lab\",\"team\":\"red\"}', 'running', -1, 'gait', 10, 2, \
         0.25, 1, FALSE, 1000, 2000, $1)",
        "INSERT INTO operations (name, study_id, done, created_ms, updated_ms) VALUES ('operations/old', 'old', FALSE, 1000, 1000)",
        "INSERT INTO trials (study_id, id, scope, phase, params, objective, terms, state, created_ms) VALUES \
         ('old', 1, 0, 'search:0', '[[\"mass_kg\",1.5]]', 0.25, '[[\"tracking\",0.25]]', 'complete', 2000), \
         ('old', 2, 0, 'search:0', '[[\"mass_kg\",2.5]]', 0.75, '[[\"tracking\",0.75]]', 'complete', 2000)",
        "INSERT INTO checkpoints (study_id, evaluations, best_objective, at_ms) VALUES ('old', 2, 0.25, 2000)",
    ];
    for q in sql {
        match &old.raw {
            Raw::Sqlite(p) => sqlx::query(q).bind(vec![7u8, 8]).execute(p).await.map(|_| ()),
            Raw::Pg(p) => sqlx::query(q).bind(vec![7u8, 8]).execute(p).await.map(|_| ()),
        }
        .unwrap_or_else(|e| panic!("{q}: {e}"));
    }
    let store = old.open().await;
    let s = store.get_study("old").await.unwrap();
    assert_eq!((s.seed, s.evaluations, s.best_objective, s.resumed), (u64::MAX, 2, Some(0.25), 1));
    assert_eq!(store.study_request("old").await.unwrap(), vec![7, 8]);
    let red = StudyFilter { labels: [("team".into(), "red".into())].into(), ..Default::default() };
    let listed = store.list_studies(&red, &PageRequest::default()).await.unwrap();
    assert_eq!(listed.items, vec![s.clone()], "0002 filled the label rows from the JSON labels");
    let by_objective = TrialFilter { order: TrialOrder::Objective, ..Default::default() };
    let page = store.list_trials("old", &by_objective, &PageRequest::default()).await.unwrap();
    assert_eq!(page.page.items.iter().map(|t| t.id).collect::<Vec<_>>(), [1, 2]);
    assert_eq!(page.page.items[1].trial.params, vec![("mass_kg".to_string(), 2.5)]);
    let curve = |points: &[(u64, f64)]| {
        points
            .iter()
            .map(|&(evaluation, best_objective)| ConvergencePoint { evaluation, best_objective })
            .collect::<Vec<_>>()
    };
    assert_eq!(store.convergence("old", 10).await.unwrap(), curve(&[(1, 0.25)]), "0002 filled the curve");
    let mut next = trials(&mut Rng(1), 3);
    next[1].objective = 0.125;
    assert_eq!(store.append_trials("old", "gait", &next).await.unwrap().evaluations, 5);
    assert_eq!(store.convergence("old", 10).await.unwrap(), curve(&[(1, 0.25), (4, 0.125)]));
    assert_eq!(store.all_trials("old").await.unwrap()[2].id, 3);
    assert_eq!(store.unfinished().await.unwrap(), vec![store.get_study("old").await.unwrap()]);
    let again = store.create_study(new_study("new", "r-old", StudyKind::Gait, &[])).await.unwrap();
    assert!(!again.created, "the old request id is still known");
    drop(store);
    old.finish().await;
}
