"""train.benchmark.protocol against known answers (and against rliable where it imports)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from train.benchmark import protocol as P


def _brute_poi(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) by counting every pair of runs on every task (a tie counts 1/2)."""
    per_task = []
    for t in range(x.shape[1]):
        wins = sum((a > b) + 0.5 * (a == b) for a in x[:, t] for b in y[:, t])
        per_task.append(wins / (x.shape[0] * y.shape[0]))
    return float(np.mean(per_task))


# ---- IQM and mean


def test_iqm_of_0_to_99_is_the_mean_of_25_to_74():
    assert P.iqm(np.arange(100)) == 49.5
    assert P.iqm(np.arange(100).reshape(20, 5)) == 49.5  # over all runs × tasks
    assert P.iqm(np.arange(25, 75)) == 49.5


def test_iqm_ignores_the_outer_quartiles():
    x = np.array([-1e9, 1.0, 2.0, 3.0, 4.0, 1e9, 5.0, 6.0]).reshape(4, 2)  # cuts 2 per end
    assert P.iqm(x) == pytest.approx(3.5)


@pytest.mark.parametrize("shape", [(3, 1), (5, 4), (7, 3), (10, 10), (1, 1)])
def test_iqm_agrees_with_scipy_trim_mean(shape):
    x = np.random.default_rng(sum(shape)).normal(size=shape)
    assert P.iqm(x) == pytest.approx(stats.trim_mean(x, 0.25, axis=None), abs=1e-12)


def test_kernels_broadcast_over_leading_axes():
    x = np.random.default_rng(1).random((6, 5, 3))
    y = np.random.default_rng(2).random((6, 4, 3))
    np.testing.assert_allclose(P.iqm(x), [P.iqm(m) for m in x])
    np.testing.assert_allclose(P.mean_score(x), x.mean(axis=(1, 2)))
    np.testing.assert_allclose(P.probability_of_improvement(x, y),
                               [P.probability_of_improvement(a, b) for a, b in zip(x, y)])


# ---- probability of improvement


def test_probability_of_improvement_is_the_pairwise_count():
    rng = np.random.default_rng(3)
    x = rng.integers(0, 4, (5, 3)).astype(float)  # small integers: plenty of ties
    y = rng.integers(0, 4, (7, 3)).astype(float)
    assert P.probability_of_improvement(x, y) == pytest.approx(_brute_poi(x, y), abs=1e-12)
    assert P.probability_of_improvement(x, y) + P.probability_of_improvement(y, x) == \
        pytest.approx(1.0)


def test_probability_of_improvement_is_mann_whitney_u_over_pairs():
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(6, 1)), rng.normal(0.5, size=(9, 1))
    u = stats.mannwhitneyu(x[:, 0], y[:, 0], alternative="greater").statistic
    assert P.probability_of_improvement(x, y) == pytest.approx(u / 54)


def test_probability_of_improvement_identical_and_dominated():
    x = np.random.default_rng(5).random((5, 4))
    assert P.probability_of_improvement(x, x) == 0.5
    assert P.probability_of_improvement(x + 2.0, x) == 1.0
    assert P.probability_of_improvement(x, x + 2.0) == 0.0
    # dominated on half the tasks, identical on the other half
    y = x.copy()
    y[:, :2] -= 2.0
    assert P.probability_of_improvement(x, y) == pytest.approx(0.75)


# ---- performance profiles


def test_performance_profile_fractions_on_hand_made_data():
    scores = {"a": np.array([[0.1, 0.5], [0.9, 1.2]]), "b": np.array([[2.0, 2.0]])}
    prof = P.performance_profile(scores, [-1.0, 0.0, 0.5, 1.0, 3.0], reps=200, seed=0)
    np.testing.assert_array_equal(prof["a"][0], [1.0, 1.0, 0.5, 0.25, 0.0])  # strictly above
    np.testing.assert_array_equal(prof["b"][0], [1.0, 1.0, 1.0, 1.0, 0.0])
    low, high = prof["a"][1]
    assert low.shape == high.shape == (5,)
    assert np.all(low <= prof["a"][0]) and np.all(prof["a"][0] <= high)
    # one run: every resample is that run, so the band is the point
    np.testing.assert_array_equal(prof["b"][1], np.vstack([prof["b"][0]] * 2))


# ---- stratified bootstrap


def test_interval_contains_the_point_estimate_and_is_reproducible():
    x = np.random.default_rng(6).normal(size=(10, 4))
    low, high = P.stratified_bootstrap_ci(x, P.iqm, reps=1000, seed=7)
    assert low < P.iqm(x) < high
    assert (low, high) == P.stratified_bootstrap_ci(x, P.iqm, reps=1000, seed=7)
    assert (low, high) != P.stratified_bootstrap_ci(x, P.iqm, reps=1000, seed=8)
    g1, g2 = np.random.default_rng(9), np.random.default_rng(9)
    assert P.stratified_bootstrap_ci(x, P.iqm, reps=300, seed=g1) == \
        P.stratified_bootstrap_ci(x, P.iqm, reps=300, seed=g2)


def test_interval_shrinks_with_more_runs():
    rng = np.random.default_rng(10)
    widths = []
    for runs in (5, 20, 80):
        low, high = P.stratified_bootstrap_ci(rng.normal(size=(runs, 4)), P.iqm, reps=1000,
                                              seed=0)
        widths.append(high - low)
    assert widths[0] > 1.5 * widths[1] > 2.25 * widths[2]


def test_resampling_is_within_each_task():
    # every run of a task scores the same: a within-task resample is the matrix itself, while a
    # resample pooling the tasks' runs would mix the columns and spread the mean
    x = np.tile([0.0, 1.0, 10.0], (6, 1))
    assert P.stratified_bootstrap_ci(x, P.mean_score, reps=500, seed=0) == pytest.approx((11 / 3,) * 2)
    # each resampled column holds only that column's values
    y = np.arange(8)[:, None] + 100.0 * np.arange(3)  # task t holds 100 t + 0..7

    def task_of_each_score(s):
        return (s // 100).reshape(len(s), -1)

    low, high = P.stratified_bootstrap_ci(y, task_of_each_score, reps=200, seed=0)
    np.testing.assert_array_equal(low, np.tile([0, 1, 2], 8))
    np.testing.assert_array_equal(high, low)


def test_bootstrap_matches_a_loop_over_resamples_and_tasks():
    x = np.random.default_rng(18).normal(size=(6, 3))
    reps, runs, tasks = 300, *x.shape
    idx = np.random.default_rng(19).integers(0, runs, (reps, runs, tasks))  # the same draws
    stat = []
    for k in range(reps):
        sample = np.empty_like(x)
        for t in range(tasks):
            sample[:, t] = x[idx[k, :, t], t]
        stat.append(stats.trim_mean(sample, 0.25, axis=None))
    expected = np.percentile(stat, [2.5, 97.5])
    assert P.stratified_bootstrap_ci(x, P.iqm, reps=reps, seed=19) == pytest.approx(expected)


def test_tuple_of_arrays_is_resampled_independently():
    # x and y each have identical runs within a task, so P(X > Y) never moves under resampling
    x, y = np.tile([1.0, 0.0], (4, 1)), np.tile([0.0, 1.0], (9, 1))
    assert P.stratified_bootstrap_ci((x, y), P.probability_of_improvement, reps=200,
                                     seed=0) == (0.5, 0.5)
    rng = np.random.default_rng(11)
    x, y = rng.normal(size=(6, 3)), rng.normal(size=(4, 3))
    low, high = P.stratified_bootstrap_ci((x, y), P.probability_of_improvement, reps=1000,
                                          seed=0)
    assert low < P.probability_of_improvement(x, y) < high


def test_chunked_resamples_give_the_interval_of_one_batch(monkeypatch):
    x = np.random.default_rng(12).random((5, 3))
    one = P.stratified_bootstrap_ci(x, P.iqm, reps=100, seed=0)
    monkeypatch.setattr(P, "_CHUNK", 15 * 7)  # 7 resamples per chunk, the last one short
    # the chunks draw the same stream of run indices as one batch
    assert P.stratified_bootstrap_ci(x, P.iqm, reps=100, seed=0) == pytest.approx(one)


# ---- aggregate and pairwise improvement


def test_aggregate_over_and_per_task():
    rng = np.random.default_rng(13)
    scores = {"mappo/gnn": rng.random((5, 3)), "ippo/mlp": rng.random((8, 3)) + 1.0}
    agg = P.aggregate(scores, tasks=["aggregation", "obstacles", "rendezvous"], reps=500,
                      seed=0)
    assert list(agg) == list(scores)
    for cell, m in scores.items():
        rec = agg[cell]
        assert rec["iqm"] == pytest.approx(stats.trim_mean(m, 0.25, axis=None))
        assert rec["mean"] == pytest.approx(m.mean())
        assert rec["low"] <= rec["iqm"] <= rec["high"]
        assert rec["mean_low"] <= rec["mean"] <= rec["mean_high"]
        assert (rec["runs"], rec["tasks"]) == (m.shape[0], 3)
        assert list(rec["per_task"]) == ["aggregation", "obstacles", "rendezvous"]
        for j, task in enumerate(rec["per_task"].values()):
            assert task["iqm"] == pytest.approx(stats.trim_mean(m[:, j], 0.25))
            assert task["mean"] == pytest.approx(m[:, j].mean())
            assert task["low"] <= task["iqm"] <= task["high"]
    assert agg == P.aggregate(scores, tasks=["aggregation", "obstacles", "rendezvous"],
                              reps=500, seed=0)


def test_pairwise_improvement():
    rng = np.random.default_rng(14)
    scores = {"a": rng.random((5, 2)), "b": rng.random((6, 2)) + 2.0, "c": rng.random((4, 2))}
    out = P.pairwise_improvement(scores, reps=300, seed=0)
    assert list(out) == [("a", "b"), ("a", "c"), ("b", "c")]
    assert out[("a", "b")] == {"p": 0.0, "low": 0.0, "high": 0.0}
    assert out[("b", "c")]["p"] == 1.0
    rec = out[("a", "c")]
    assert rec["p"] == pytest.approx(_brute_poi(scores["a"], scores["c"]))
    assert rec["low"] <= rec["p"] <= rec["high"]
    assert list(P.pairwise_improvement(scores, pairs=[("c", "a")], reps=10, seed=0)) == \
        [("c", "a")]


# ---- cells as {task: runs}: other seed counts per task, missing tasks


def test_cells_by_task_give_the_matrix_values_on_a_full_matrix():
    m = np.random.default_rng(15).random((6, 3))
    by_task = {t: m[:, j] for j, t in enumerate(["a", "b", "c"])}
    rec = P.aggregate_tasks(by_task, reps=400, seed=0)
    full = P.aggregate({"x": m}, tasks=["a", "b", "c"], reps=400, seed=0)["x"]
    for key in ("iqm", "mean"):
        assert rec[key] == pytest.approx(full[key])
    assert rec["low"] <= rec["iqm"] <= rec["high"]
    assert rec["mean_low"] <= rec["mean"] <= rec["mean_high"]
    assert (rec["runs"], rec["tasks"]) == ({"a": 6, "b": 6, "c": 6}, 3)
    for t, task in rec["per_task"].items():
        assert task["iqm"] == pytest.approx(full["per_task"][t]["iqm"])
    taus = np.linspace(0, 1, 11)
    fraction, band = P.profile_tasks(by_task, taus, reps=300, seed=0)
    np.testing.assert_allclose(fraction, P.performance_profile({"x": m}, taus, 10, 0)["x"][0])
    assert band.shape == (2, 11) and np.all(band[0] <= fraction + 1e-12)
    y = np.random.default_rng(16).random((4, 3)) + 0.3
    out = P.improvement_tasks(by_task, {t: y[:, j] for j, t in enumerate("abc")}, 300, 0)
    assert out["p"] == pytest.approx(_brute_poi(m, y))
    assert out["low"] <= out["p"] <= out["high"] and out["tasks"] == ["a", "b", "c"]
    assert rec == P.aggregate_tasks(by_task, reps=400, seed=0)  # reproducible


def test_cells_with_other_seed_counts_per_task():
    # 0..9 on one task, 0.5 x 9 on the other: 19 pooled scores, 4 cut per end
    rec = P.aggregate_tasks({"a": np.arange(10) / 10, "b": np.full(9, 0.5)}, reps=300, seed=1)
    assert rec["iqm"] == pytest.approx((0.4 + 10 * 0.5) / 11)
    assert rec["mean"] == pytest.approx((0.45 + 0.5) / 2)  # each task once
    assert rec["runs"] == {"a": 10, "b": 9}
    assert rec["per_task"]["a"]["iqm"] == pytest.approx(0.45)
    # P(X > Y) over the shared task only
    out = P.improvement_tasks({"b": [0.2, 0.3, 0.8]}, {"a": [0.0], "b": [0.3, 0.7, 0.9]}, 200, 0)
    assert out["p"] == pytest.approx(2.5 / 9) and out["tasks"] == ["b"]
    with pytest.raises(ValueError, match="share no task"):
        P.improvement_tasks({"a": [1.0]}, {"b": [1.0]})
    with pytest.raises(ValueError, match="per_task is empty"):
        P.aggregate_tasks({})


# ---- bad input fails early, naming the parameter


@pytest.mark.parametrize("call, match", [
    (lambda: P.iqm(np.empty((0, 3))), "scores is empty"),
    (lambda: P.iqm([[1.0, np.nan]]), "non-finite"),
    (lambda: P.probability_of_improvement(np.ones((3, 2)), np.ones((3, 4))), "2 tasks"),
    (lambda: P.aggregate({}), "score_dict is empty"),
    (lambda: P.aggregate({"a": np.ones((3, 2)), "b": np.ones((3, 4))}), "same tasks"),
    (lambda: P.aggregate({"a": np.ones(3)}), r"score_dict\['a'\] must be a \(runs, tasks\)"),
    (lambda: P.aggregate({"a": np.ones((3, 2))}, tasks=["x"]), "tasks has 1 names"),
    (lambda: P.stratified_bootstrap_ci(np.ones((3, 2)), P.iqm, reps=0), "reps"),
    (lambda: P.stratified_bootstrap_ci(np.ones((3, 2)), P.iqm, confidence=1.0), "confidence"),
    (lambda: P.stratified_bootstrap_ci((np.ones((3, 2)), np.ones((3, 1))),
                                       P.probability_of_improvement), "same tasks"),
    (lambda: P.stratified_bootstrap_ci(np.ones((3, 2)), lambda s: float(s.mean())),
     "broadcast over a leading axis"),
    (lambda: P.performance_profile({"a": np.ones((3, 2))}, []), "taus"),
    (lambda: P.pairwise_improvement({"a": np.ones((3, 2))}, pairs=[("a", "z")]), "'z'"),
])
def test_bad_input_is_refused(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# ---- plots


def test_plots_are_written_atomically(tmp_path):
    pytest.importorskip("matplotlib")
    rng = np.random.default_rng(15)
    scores = {"a": rng.random((4, 3)), "b": rng.random((4, 3)) + 0.5}
    taus = np.linspace(0.0, 2.0, 21)
    paths = [
        P.plot_performance_profiles(tmp_path / "plots/performance_profiles.png",
                                    P.performance_profile(scores, taus, reps=100, seed=0), taus),
        P.plot_probability_of_improvement(tmp_path / "plots/probability_of_improvement.png",
                                          P.pairwise_improvement(scores, reps=100, seed=0)),
    ]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == \
        ["performance_profiles.png", "probability_of_improvement.png"]  # no temporary left


# ---- the maintained library, where it imports


def test_point_estimates_agree_with_rliable():
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(16)
    x, y = rng.normal(size=(10, 4)), rng.normal(0.3, size=(8, 4))
    assert P.iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert P.mean_score(x) == pytest.approx(metrics.aggregate_mean(x))
    assert P.probability_of_improvement(x, y) == \
        pytest.approx(metrics.probability_of_improvement(x, y))
    rly = pytest.importorskip("rliable.library")
    taus = np.linspace(-2.0, 2.0, 9)
    prof = P.performance_profile({"x": x}, taus, reps=10, seed=0)["x"][0]
    np.testing.assert_allclose(prof, rly.score_distributions(x, taus))


def test_intervals_agree_with_rliable(monkeypatch):
    rly = pytest.importorskip("rliable.library")
    metrics = pytest.importorskip("rliable.metrics")
    import inspect

    import arch.bootstrap as arch_bs

    # arch >= 8 (the only arch that imports beside pandas 3) took random_state away, which
    # rliable 1.2.0 still passes (as None, and never uses): drop it
    for cls in (arch_bs.IIDBootstrap, arch_bs.IndependentSamplesBootstrap):
        if "random_state" not in inspect.signature(cls.__init__).parameters:
            def init(self, *args, random_state=None, _init=cls.__init__, **kwargs):
                _init(self, *args, **kwargs)
            monkeypatch.setattr(cls, "__init__", init)
    rng = np.random.default_rng(17)
    scores = {"x": rng.normal(size=(10, 4)), "y": rng.normal(0.3, size=(8, 4))}
    # rliable resamples from numpy's global RNG: seed it, and put it back after
    state = np.random.get_state()  # noqa: NPY002
    np.random.seed(0)  # noqa: NPY002
    try:
        _, intervals = rly.get_interval_estimates(
            scores, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=2000)
        _, poi_intervals = rly.get_interval_estimates(
            {"xy": [scores["x"], scores["y"]]},
            lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=1000)
    finally:
        np.random.set_state(state)  # noqa: NPY002
    ours = P.aggregate(scores, reps=2000, seed=0)
    for cell in scores:
        assert ours[cell]["low"] == pytest.approx(intervals[cell][0, 0], abs=0.05)
        assert ours[cell]["high"] == pytest.approx(intervals[cell][1, 0], abs=0.05)
    ours = P.pairwise_improvement(scores, reps=1000, seed=0)[("x", "y")]
    assert ours["low"] == pytest.approx(poi_intervals["xy"][0, 0], abs=0.05)
    assert ours["high"] == pytest.approx(poi_intervals["xy"][1, 0], abs=0.05)
