//! Studies: create, get, idempotency, listing, deletion, the run's life (running, cancel,
//! finish), on both backends.

use std::sync::Arc;

use swarmgear_store::{
    Outcome, PageRequest, Store, StoreError, Study, StudyError, StudyFilter, StudyKind, StudyState,
};

use crate::support::*;

crate::both!(
    create_and_get,
    idempotent_create,
    concurrent_create_race,
    list_studies,
    delete_study,
    life_of_a_study
);

async fn create_and_get(store: &dyn Store, t: &Target) {
    let new = new_study("s-1", "", StudyKind::Gait, &[("team", "a"), ("site", "b")]);
    let created = store.create_study(new.clone()).await.unwrap();
    assert!(created.created);
    let s = created.study;
    assert_eq!((s.id.as_str(), s.request_id.as_str(), s.display_name.as_str()), ("s-1", "", "study s-1"));
    assert_eq!((s.kind, s.state, s.seed), (StudyKind::Gait, StudyState::Queued, u64::MAX - 7));
    assert_eq!(s.labels, new.labels);
    assert_eq!((s.evaluations, s.best_objective, s.resumed, s.cancel_requested), (0, None, 0, false));
    assert_eq!((s.stage.as_str(), s.budget, s.error.as_ref()), ("", 0, None));
    assert_eq!(s.created_ms, s.updated_ms);
    assert_eq!(store.get_study("s-1").await.unwrap(), s);
    assert_eq!(store.study_request("s-1").await.unwrap(), new.request);
    assert!(!t.raw.operation_done("s-1").await);
    assert!(matches!(store.get_study("nope").await, Err(StoreError::NotFound(_))));
    assert!(matches!(store.study_request("nope").await, Err(StoreError::NotFound(_))));
    // a second study with the same id (no request id) is the caller's bug
    assert!(matches!(store.create_study(new).await, Err(StoreError::Invalid(_))));
    store.ping().await.unwrap();
}

async fn idempotent_create(store: &dyn Store, t: &Target) {
    let first = store.create_study(new_study("a", "req-1", StudyKind::Sweep, &[("x", "1")])).await.unwrap();
    assert!(first.created);
    // a retry with another id and other data gets the first study back and writes nothing
    let again = store.create_study(new_study("b", "req-1", StudyKind::Gait, &[("y", "2")])).await.unwrap();
    assert!(!again.created);
    assert_eq!(again.study, first.study);
    assert_eq!(t.raw.count("SELECT COUNT(*) FROM studies WHERE id <> $1", "").await, 1);
    assert_eq!(t.raw.count("SELECT COUNT(*) FROM operations WHERE study_id <> $1", "").await, 1);
    assert_eq!(t.raw.count("SELECT COUNT(*) FROM study_labels WHERE study_id = $1", "b").await, 0);
    // without a request id every create is new
    for id in ["c", "d"] {
        assert!(store.create_study(new_study(id, "", StudyKind::Sweep, &[])).await.unwrap().created);
    }
    assert_eq!(t.raw.count("SELECT COUNT(*) FROM studies WHERE request_id = $1", "").await, 2);
}

async fn concurrent_create_race(store: &dyn Store, t: &Target) {
    // Half the creates through this store, half through a second one on the same database (a
    // second replica), all at once.
    let other: Arc<dyn Store> = swarmgear_store::open(&t.url).await.unwrap();
    let create = |i: usize| {
        let store: &dyn Store = if i.is_multiple_of(2) { store } else { &*other };
        store.create_study(new_study(&format!("race-{i}"), "same", StudyKind::Formation, &[]))
    };
    let (a, b, c, d, e, f, g, h) =
        tokio::join!(create(0), create(1), create(2), create(3), create(4), create(5), create(6), create(7));
    let results: Vec<_> = [a, b, c, d, e, f, g, h].into_iter().map(Result::unwrap).collect();
    assert_eq!(results.iter().filter(|c| c.created).count(), 1, "exactly one create wins");
    let winner = &results.iter().find(|c| c.created).unwrap().study;
    assert!(results.iter().all(|c| &c.study == winner));
    assert_eq!(t.raw.count("SELECT COUNT(*) FROM studies WHERE request_id = $1", "same").await, 1);
    assert_eq!(t.raw.count("SELECT COUNT(*) FROM operations WHERE study_id <> $1", "").await, 1);
    assert_eq!(store.get_study(&winner.id).await.unwrap(), *winner);
}

/// Every page of a listing, checking pages join with no gap or duplicate.
async fn all_pages(store: &dyn Store, filter: &StudyFilter, size: usize) -> Vec<Study> {
    let mut out = Vec::new();
    let mut token = String::new();
    loop {
        let page = store.list_studies(filter, &PageRequest { size, token: token.clone() }).await.unwrap();
        assert!(page.items.len() <= if size == 0 { 100 } else { size });
        out.extend(page.items);
        if page.next_token.is_empty() {
            return out;
        }
        token = page.next_token;
    }
}

async fn list_studies(store: &dyn Store, _t: &Target) {
    let kinds = [StudyKind::Formation, StudyKind::Gait, StudyKind::Sweep];
    let mut rng = Rng(7);
    // ids not in creation order, so ties on created_ms are broken by id, not insertion
    for i in 0..30u64 {
        let id = format!("{:02}-{}", rng.below(100), i);
        let team = ["red", "blue"][(i % 2) as usize];
        let site = ["x", "y", "z"][(i % 3) as usize];
        store
            .create_study(new_study(&id, "", kinds[(i % 3) as usize], &[("team", team), ("site", site)]))
            .await
            .unwrap();
        if i % 4 == 0 {
            store.mark_running(&id, "formation", 10, false).await.unwrap();
        }
        if i % 7 == 0 {
            tokio::time::sleep(std::time::Duration::from_millis(2)).await;
        }
    }
    let everything = all_pages(store, &StudyFilter::default(), 1000).await;
    assert_eq!(everything.len(), 30);
    let mut expected = everything.clone();
    expected.sort_by(|a, b| (b.created_ms, &b.id).cmp(&(a.created_ms, &a.id)));
    assert_eq!(everything, expected, "newest first, then id descending");

    let filters = [
        StudyFilter::default(),
        StudyFilter { kind: Some(StudyKind::Gait), ..Default::default() },
        StudyFilter { state: Some(StudyState::Running), ..Default::default() },
        StudyFilter { labels: [("team".into(), "red".into())].into(), ..Default::default() },
        StudyFilter {
            labels: [("team".into(), "blue".into()), ("site".into(), "z".into())].into(),
            ..Default::default()
        },
        StudyFilter {
            kind: Some(StudyKind::Sweep),
            state: Some(StudyState::Queued),
            labels: [("site".into(), "z".into())].into(),
        },
        StudyFilter { labels: [("team".into(), "green".into())].into(), ..Default::default() },
    ];
    for filter in &filters {
        let brute: Vec<Study> = expected
            .iter()
            .filter(|s| filter.kind.is_none_or(|k| s.kind == k))
            .filter(|s| filter.state.is_none_or(|st| s.state == st))
            .filter(|s| filter.labels.iter().all(|(k, v)| s.labels.get(k) == Some(v)))
            .cloned()
            .collect();
        for size in [1, 4, 7, 0] {
            assert_eq!(all_pages(store, filter, size).await, brute, "{filter:?} in pages of {size}");
        }
    }
    for token in ["garbage", "s1.notanumber.x", "i1.3"] {
        let got =
            store.list_studies(&StudyFilter::default(), &PageRequest { size: 3, token: token.into() }).await;
        assert!(matches!(got, Err(StoreError::Invalid(_))), "{token}: {got:?}");
    }
}

async fn delete_study(store: &dyn Store, t: &Target) {
    store.create_study(new_study("d", "", StudyKind::Gait, &[("k", "v")])).await.unwrap();
    store.create_study(new_study("keep", "", StudyKind::Gait, &[("k", "v")])).await.unwrap();
    let mut rng = Rng(3);
    store.append_trials("d", "gait", &trials(&mut rng, 20)).await.unwrap();
    store.append_trials("keep", "gait", &trials(&mut rng, 5)).await.unwrap();
    assert!(matches!(store.delete_study("d").await, Err(StoreError::Invalid(_))), "queued");
    store.mark_running("d", "gait", 40, false).await.unwrap();
    assert!(matches!(store.delete_study("d").await, Err(StoreError::Invalid(_))), "running");
    store.finish("d", &Outcome::Succeeded(vec![9])).await.unwrap();
    store.delete_study("d").await.unwrap();
    assert!(matches!(store.get_study("d").await, Err(StoreError::NotFound(_))));
    assert!(matches!(store.delete_study("d").await, Err(StoreError::NotFound(_))));
    for table in [
        "SELECT COUNT(*) FROM trials WHERE study_id = $1",
        "SELECT COUNT(*) FROM checkpoints WHERE study_id = $1",
        "SELECT COUNT(*) FROM operations WHERE study_id = $1",
        "SELECT COUNT(*) FROM study_labels WHERE study_id = $1",
        "SELECT COUNT(*) FROM improvements WHERE study_id = $1",
    ] {
        assert_eq!(t.raw.count(table, "d").await, 0, "{table}");
        assert!(t.raw.count(table, "keep").await > 0, "{table}");
    }
}

async fn life_of_a_study(store: &dyn Store, t: &Target) {
    for id in ["old", "mid", "new", "done"] {
        store.create_study(new_study(id, "", StudyKind::Mission, &[])).await.unwrap();
        tokio::time::sleep(std::time::Duration::from_millis(3)).await;
    }
    store.mark_running("mid", "gait", 120, false).await.unwrap();
    store.mark_running("mid", "formation", 80, true).await.unwrap();
    store.mark_running("mid", "formation", 80, true).await.unwrap();
    let mid = store.get_study("mid").await.unwrap();
    assert_eq!(
        (mid.state, mid.stage.as_str(), mid.budget, mid.resumed),
        (StudyState::Running, "formation", 80, 2)
    );
    assert!(matches!(store.mark_running("nope", "x", 1, false).await, Err(StoreError::NotFound(_))));

    store.finish("done", &Outcome::Succeeded(vec![1, 2, 3])).await.unwrap();
    let ids: Vec<String> = store.unfinished().await.unwrap().into_iter().map(|s| s.id).collect();
    assert_eq!(ids, ["old", "mid", "new"], "queued or running, oldest first");

    assert!(!store.cancel_requested("new").await.unwrap());
    store.request_cancel("new").await.unwrap();
    assert!(store.cancel_requested("new").await.unwrap());
    assert!(store.get_study("new").await.unwrap().cancel_requested);
    assert!(!store.cancel_requested("old").await.unwrap());
    assert!(matches!(store.request_cancel("nope").await, Err(StoreError::NotFound(_))));
    assert!(matches!(store.cancel_requested("nope").await, Err(StoreError::NotFound(_))));

    let done = store.get_study("done").await.unwrap();
    assert_eq!((done.state, done.error.as_ref()), (StudyState::Succeeded, None));
    assert_eq!(store.study_result("done").await.unwrap(), Some(vec![1, 2, 3]));
    assert!(t.raw.operation_done("done").await);
    assert!(!t.raw.operation_done("old").await);

    store.finish("new", &Outcome::Cancelled("by the operator".into())).await.unwrap();
    let new = store.get_study("new").await.unwrap();
    assert_eq!(new.state, StudyState::Cancelled);
    assert_eq!(new.error, Some(StudyError { code: 1, message: "by the operator".into() }));
    assert_eq!(store.study_result("new").await.unwrap(), None);

    let error = StudyError { code: 9, message: "infeasible: spacing".into() };
    store.finish("mid", &Outcome::Failed(error.clone())).await.unwrap();
    let mid = store.get_study("mid").await.unwrap();
    assert_eq!((mid.state, mid.error), (StudyState::Failed, Some(error)));
    assert!(t.raw.operation_done("mid").await);
    assert!(matches!(store.finish("nope", &Outcome::Succeeded(vec![])).await, Err(StoreError::NotFound(_))));
    assert!(matches!(store.study_result("nope").await, Err(StoreError::NotFound(_))));
    let ids: Vec<String> = store.unfinished().await.unwrap().into_iter().map(|s| s.id).collect();
    assert_eq!(ids, ["old"]);
}
