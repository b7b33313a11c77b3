"""Studies through the package: CreateStudy + google.longrunning.Operations against the real
server with a SQLite store (`--store`): tune with progress, idempotent retries, listing, paging,
comparison, cancellation, schedules as arrays."""

import math
import uuid

import grpc
import numpy as np
import pytest

import swarmgear
from swarmgear import pb

from helpers import PAPER_SQUARE, small_formation

SUCCEEDED = pb.studies.STUDY_STATE_SUCCEEDED


@pytest.fixture(scope="module")
def tuned(client):
    """One formation study from the paper-square TOML, with the progress it reported: a particle
    swarm spending its whole budget over a ring (a star's populations run in candidate lanes and
    end too soon), so the run lasts long enough for several progress reports."""
    seen = []
    spec = small_formation(evaluations=3000)
    spec["tuning"]["budget"]["solver"] = "SOLVER_PARTICLE_SWARM"
    spec["swarm"]["topology"] = {"preset": {"preset": "TOPOLOGY_PRESET_RING", "followers": 3}}
    result = client.tune(
        spec,
        kind="formation",
        display_name="paper-square small",
        labels={"suite": "python", "case": "tuned"},
        progress=seen.append,
        poll_s=0.02,
    )
    return result, seen


def test_tune_reports_rising_progress_and_a_formation_result(client, tuned):
    result, seen = tuned
    assert isinstance(result, swarmgear.Result) and result.kind == "formation"
    assert isinstance(result.response, pb.swarmgear.TuneFormationResponse)
    done = [m.evaluations_done for m in seen]
    assert done == sorted(done), done
    assert len(set(done)) >= 2, f"progress never moved: {done}"
    assert all(m.study == result.study for m in seen)
    assert result.metadata.state == SUCCEEDED
    study = client.study(result.study)
    assert study.state == SUCCEEDED and study.display_name == "paper-square small"
    assert study.kind == pb.studies.STUDY_KIND_FORMATION
    assert done[-1] == study.evaluations > 0
    # ζ = 1 by construction (D = 2 sqrt(M K)), recomputed here from M, D, K.
    p = result.params
    assert abs(p.damping_n_s_m / (2.0 * math.sqrt(p.mass_kg * p.stiffness_n_m)) - 1.0) < 1e-9


def test_drone_schedule_as_arrays(tuned):
    result, _ = tuned
    tracks = result.drone_schedule()
    assert sorted(tracks) == [1, 2, 3]
    period = result.response.schedule.period_s
    for follower, tr in tracks.items():
        n = tr.t.shape[0]
        assert n > 100
        assert tr.t.shape == (n,) and tr.position.shape == (n, 3) and tr.velocity.shape == (n, 3)
        assert np.all(np.diff(tr.t) > 0)
        np.testing.assert_allclose(np.diff(tr.t), period, rtol=1e-6)
        # The paper square: 1 m side at 1 m altitude, followers on a 0.6 m circle around it.
        assert np.all(np.abs(tr.position[:, 2] - 1.0) < 0.3)
        assert 0.8 < np.ptp(tr.position[:, 0]) < 2.5
        assert np.max(np.linalg.norm(tr.velocity, axis=1)) < 2.0
    with pytest.raises(ValueError):
        result.servo_schedule()


def test_retry_with_the_same_request_id_is_the_same_operation(client):
    rid = str(uuid.uuid4())
    spec = small_formation(evaluations=20, seed=5)
    first = client.tune(spec, kind="formation", request_id=rid, wait=False)
    again = client.tune(spec, kind="formation", request_id=rid, wait=False)
    assert isinstance(first, swarmgear.Operation)
    assert first.name == again.name and first.name.startswith("operations/")
    other = client.tune(spec, kind="formation", wait=False)
    assert other.name != first.name
    a, b = first.wait(), other.wait()
    assert a.study != b.study
    # Same request and seed, same result.
    assert a.response.params == b.response.params


def test_list_and_compare_studies(client, tuned):
    label = {"run": str(uuid.uuid4())}
    a = client.tune(small_formation(20, seed=1), kind="formation", labels=label)
    b = client.tune(small_formation(30, seed=2), kind="formation", labels=label)
    listed = list(client.studies(labels=label))
    assert [s.name for s in listed] == [b.study, a.study]  # newest first
    assert {s.name for s in client.studies(kind="formation", state="succeeded", page_size=1)} >= {a.study, b.study}
    assert not [s for s in client.studies(kind="gait", labels=label)]
    cmp = client.compare(a, b.study)
    sa, sb = client.study(a), client.study(b)
    assert cmp.a.study.name == a.study and cmp.b.study.name == b.study
    assert cmp.best_objective_delta == pytest.approx(sb.best_objective - sa.best_objective)
    better = "tie" if sa.best_objective == sb.best_objective else ("a" if sa.best_objective < sb.best_objective else "b")
    assert cmp.better == better
    assert {p.name for p in cmp.params} >= {"mass_kg", "stiffness_n_m"}


def test_trials_page_through_every_evaluation(client, tuned):
    result, _ = tuned
    study = client.study(result.study)
    all_trials = list(client.trials(result))
    paged = list(client.trials(result.study, page_size=7))
    assert [t.id for t in all_trials] == list(range(1, study.evaluations + 1))
    assert [t.id for t in paged] == [t.id for t in all_trials]
    best_first = list(client.trials(result, order="objective"))
    objectives = [t.objective for t in best_first]
    assert objectives == sorted(objectives)
    assert objectives[0] == pytest.approx(study.best_objective)
    cut = objectives[len(objectives) // 2]
    below = list(client.trials(result, max_objective=cut))
    assert below and all(t.objective <= cut for t in below)
    assert len(below) == sum(o <= cut for o in objectives)


def test_cancel_a_running_study(client):
    # A particle swarm spends its whole budget (Nelder-Mead converged on paper-square within a
    # few hundred evaluations, so the study sometimes ended before the cancel reached it).
    spec = small_formation(evaluations=20000, seed=9)
    spec["tuning"]["budget"]["solver"] = "SOLVER_PARTICLE_SWARM"
    op = client.tune(spec, kind="formation", wait=False)
    op.cancel()
    with pytest.raises(swarmgear.OperationError) as info:
        op.wait(timeout_s=60)
    assert info.value.code == grpc.StatusCode.CANCELLED
    assert info.value.study == op.study
    study = client.study(op.study)
    assert study.state == pb.studies.STUDY_STATE_CANCELLED
    assert study.evaluations < 20000
    client.delete_study(op.study)
    with pytest.raises(swarmgear.RpcError) as gone:
        client.study(op.study)
    assert gone.value.code() == grpc.StatusCode.NOT_FOUND


def test_gait_study_servo_schedule(client):
    spec = {
        "walk": {"distanceM": 0.4, "trials": 1},
        "tuning": {"gaitTypes": ["GAIT_TYPE_SHOULDER_STEP"], "budget": {"evaluations": 12, "starts": 1}},
        "seed": "1",
    }
    result = client.tune(spec, kind="gait")
    tracks = result.servo_schedule()
    assert len(tracks) == 12
    for joint, tr in tracks.items():
        n = tr.t.shape[0]
        assert n > 1 and tr.goal_rad.shape == (n,) and tr.goal_ticks.shape == (n,)
        assert tr.goal_ticks.dtype == np.int64
        assert np.all(np.diff(tr.t) > 0)
        assert np.all((tr.goal_rad >= tr.min_rad - 1e-9) & (tr.goal_rad <= tr.max_rad + 1e-9)), joint
    with pytest.raises(ValueError):
        result.drone_schedule()
