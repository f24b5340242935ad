"""RIP extraction (section 2.1.1) and culling (2.1.2): fast search == brute force, planted milestones."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ripcli.characterise import culling, rip_search
from ripcli.core import rips
from ripcli.core.demonstration import Demonstration, FiducialTrack, median_speed, speeds_at
from ripcli.core.frames import rotation_onto_x
from ripcli.errors import DataError, RipcliWarning
from ripcli.simulate import scenarios

# --- builders ---------------------------------------------------------------------------------------


def smooth_walk(rng: np.random.Generator, n: int, d: int = 3, scale: float = 0.1) -> np.ndarray:
    """A random smooth trajectory of n samples spanning about ``scale`` m."""
    walk = np.cumsum(rng.normal(size=(n + 8, d)), axis=0)
    kernel = np.ones(9) / 9
    walk = np.column_stack([np.convolve(walk[:, i], kernel, mode="valid") for i in range(d)])[:n]
    return (walk - walk.mean(axis=0)) / max(np.ptp(walk), 1e-12) * scale


def planted_features(rng: np.random.Generator, sizes: list[int], milestones: list[np.ndarray],
                     dwell: int = 4, noise: float = 2e-4) -> tuple[list[np.ndarray], list[list[int]]]:
    """Smooth random features that dwell at every milestone in order, at phases (m + 1) / (M + 1)
    +- 0.1 of each demonstration; returns the features and each dwell's first sample."""
    features, starts = [], []
    for n in sizes:
        x = smooth_walk(rng, n)
        phases = (np.arange(len(milestones)) + 1) / (len(milestones) + 1)
        phases = phases + rng.uniform(-0.1, 0.1, len(milestones))
        slots = (phases * (n - dwell)).astype(int)
        for start, point in zip(slots, milestones, strict=True):
            x[start:start + dwell] = point + rng.normal(scale=noise, size=(dwell, x.shape[1]))
        features.append(x)
        starts.append([int(s) for s in slots])
    return features, starts


def minimum_jerk(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, max(n, 2))
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return a + np.outer(s, b - a)


def demonstration(pieces: list[np.ndarray], fiducials: dict[str, FiducialTrack], rng: np.random.Generator,
                  rate: float = 500.0, noise: float = 1e-4) -> Demonstration:
    positions = np.vstack(pieces)
    positions = positions + rng.normal(scale=noise, size=positions.shape)
    return Demonstration(times=np.arange(len(positions)) / rate, positions=positions, fiducials=fiducials)


def as_lists(found: list[rip_search.RipTuple]) -> list[tuple]:
    return [(tuple(r.sample_indices), r.variance, tuple(r.mean), tuple(r.span.ravel())) for r in found]


def space_time_nearest(x: np.ndarray, point: np.ndarray, t: float, scale: float) -> int:
    """Independent reference of step 1's choice (numpy's own norm, lowest index on ties)."""
    cost = np.sum((x - point) ** 2, axis=1) + (scale * (np.linspace(0, 1, len(x)) - t)) ** 2
    return int(np.flatnonzero(cost == cost.min())[0])


# --- the search engine: fast == brute force -----------------------------------------------------------


@pytest.mark.parametrize("n_demos", [2, 3])
@pytest.mark.parametrize("anchor", [0, 1])
def test_fast_search_equals_brute_force_with_planted_milestones(rng: np.random.Generator, n_demos: int,
                                                                anchor: int) -> None:
    milestones = [np.array([0.02, -0.01, 0.03]), np.array([-0.03, 0.02, 0.0])]
    for _ in range(4):
        sizes = [int(s) for s in rng.integers(30, 61, size=n_demos)]
        features, starts = planted_features(rng, sizes, milestones)
        tau = (2e-3) ** 2
        fast = rip_search.search_rips(features, tau, anchor=anchor)
        brute = rip_search.search_brute_force(features, tau, anchor=anchor)
        assert as_lists(fast) == as_lists(brute)
        # every planted dwell is represented by a tuple inside it in every demonstration
        for m, point in enumerate(milestones):
            hits = [r for r in fast if all(starts[k][m] <= r.sample_indices[k] < starts[k][m] + 4
                                           for k in range(n_demos))]
            assert len(hits) >= 1
            assert np.linalg.norm(hits[0].mean - point) < 1e-3


@given(
    data=st.data(),
    n_demos=st.integers(2, 3),
    dims=st.integers(1, 3),
    tau=st.sampled_from([1e-7, 1e-6, 4e-6, 2e-5]),
    time_scale=st.sampled_from([None, 0.0, 0.004]),
    window=st.sampled_from([0.02, 0.3]),
)
def test_fast_search_equals_brute_force_on_generated_inputs(data: st.DataObject, n_demos: int, dims: int,
                                                            tau: float, time_scale: float | None,
                                                            window: float) -> None:
    # a coarse integer grid (mm) makes exact ties between samples common
    sizes = data.draw(st.lists(st.integers(1, 14), min_size=n_demos, max_size=n_demos))
    features = [np.array(data.draw(st.lists(st.lists(st.integers(0, 4), min_size=dims, max_size=dims),
                                            min_size=n, max_size=n)), dtype=float) * 1e-3 for n in sizes]
    anchor = data.draw(st.integers(0, n_demos - 1))
    fast = rip_search.search_rips(features, tau, anchor=anchor, window=window, time_scale=time_scale)
    brute = rip_search.search_brute_force(features, tau, anchor=anchor, window=window, time_scale=time_scale)
    assert as_lists(fast) == as_lists(brute)


# --- an independent naive reference of the whole rule (steps 1-3) on tiny inputs ----------------------
# Written from the rule as _tuple_search's docstring states it, in plain Python loops over pairs and
# chains: no helper of the module (no _representatives, _runs, _saddle_pieces, sq_dist, tuple_stats).
# The inputs are dyadic (coordinates k / 256 m, I_k - 1 a power of two, N in {2, 4}, sqrt(tau) a
# multiple of 1/256): every sum, mean and variance is then exact in floating point, so ties are real
# ties and both implementations must agree bit for bit.


def naive_rips(features: list[np.ndarray], tau: float, *, anchor: int = 0, window: float = 0.02,
               time_scale: float | None = None) -> list[tuple[list[int], float, list[list[int]]]]:
    n, sizes = len(features), [len(x) for x in features]
    s = 10.0 * math.sqrt(tau) if time_scale is None else time_scale
    stay = 2.0 * math.sqrt(tau)
    x = [[[float(v) for v in row] for row in f] for f in features]

    def dist2(a: list[float], b: list[float]) -> float:
        return sum((p - q) ** 2 for p, q in zip(a, b, strict=True))

    def phase(k: int, i: int) -> float:
        return i / (sizes[k] - 1) if sizes[k] > 1 else 0.0

    def variance_of(tup: list[int]) -> tuple[float, list[float]]:
        mean = [sum(x[k][tup[k]][d] for k in range(n)) / n for d in range(len(x[0][0]))]
        return sum(dist2(x[k][tup[k]], mean) for k in range(n)) / n, mean

    # step 1: one anchored tuple per anchor sample, nearest in space-time, ties to the lowest index
    candidates = []
    for t in range(sizes[anchor]):
        tup = []
        for k in range(n):
            if k == anchor:
                tup.append(t)
                continue
            costs = [dist2(x[k][i], x[anchor][t]) + (s * phase(k, i) - s * phase(anchor, t)) ** 2
                     for i in range(sizes[k])]
            tup.append(costs.index(min(costs)))
        if variance_of(tup)[0] < tau:
            candidates.append(tup)
    if not candidates:
        return []
    windows = [max(1, math.floor(window * (size - 1))) for size in sizes]

    # step 2: runs, single linkage
    m = len(candidates)
    neighbours: list[set[int]] = [set() for _ in range(m)]
    for i in range(m):
        for j in range(i + 1, m):
            a, b = candidates[i], candidates[j]
            if abs(b[anchor] - a[anchor]) > windows[anchor]:
                continue
            ok = []
            for k in range(n):
                near = abs(b[k] - a[k]) <= windows[k]
                if not near and j == i + 1:  # consecutive: staying in a small box, or the same place
                    lo, hi = min(a[k], b[k]), max(a[k], b[k])
                    box = [max(x[k][r][d] for r in range(lo, hi + 1)) - min(x[k][r][d] for r in range(lo, hi + 1))
                           for d in range(len(x[k][0]))]
                    near = math.sqrt(sum(v * v for v in box)) <= stay or (
                        k != anchor and math.sqrt(dist2(x[k][a[k]], x[k][b[k]])) <= stay)
                ok.append(near)
            if all(ok):
                neighbours[i].add(j)
                neighbours[j].add(i)
    runs, seen = [], set()
    for i in range(m):  # components, numbered by their first candidate in anchor order
        if i in seen:
            continue
        stack, run = [i], set()
        while stack:
            c = stack.pop()
            if c not in run:
                run.add(c)
                stack.extend(neighbours[c] - run)
        seen |= run
        runs.append(sorted(run))

    # step 3: pieces at the saddles between significant minima; one representative each
    variance = [variance_of(c)[0] for c in candidates]
    order = sorted(range(m), key=lambda c: (variance[c], candidates[c]))
    rank = {c: r for r, c in enumerate(order)}

    def step(k: int, i: int) -> float:
        if sizes[k] < 2:
            return 0.0
        before, after = max(i - 1, 0), min(i + 1, sizes[k] - 1)
        return math.sqrt(dist2(x[k][after], x[k][before])) / (after - before)

    speed = [sum(step(k, c[k]) for k in range(n)) for c in candidates]
    out = []
    for run in runs:
        r = [rank[c] for c in run]
        v = [variance[c] for c in run]
        minima = [min(range(len(run)), key=lambda i: r[i])]  # the run's best always counts
        for c in range(len(run)):
            if c == minima[0] or (c > 0 and r[c - 1] < r[c]) or (c + 1 < len(run) and r[c + 1] < r[c]):
                continue  # not a local minimum
            saddles = []
            for direction in (-1, 1):  # the highest-ranked element before the nearest lower one
                j, highest = c + direction, None
                while 0 <= j < len(run) and r[j] > r[c]:
                    highest = j if highest is None or r[j] > r[highest] else highest
                    j += direction
                if 0 <= j < len(run):
                    saddles.append(highest)
            saddle = min(saddles, key=lambda i: r[i])
            if v[saddle] >= max(4.0 * v[c], 0.25 * tau):
                minima.append(c)
        minima.sort()
        cuts = [a + max(range(b - a + 1), key=lambda i: (v[a + i], -i))  # the first highest between them
                for a, b in zip(minima, minima[1:], strict=False)]
        bounds = [0, *cuts, len(run)]
        for lo, hi in zip(bounds, bounds[1:], strict=False):
            piece = run[lo:hi]
            best = min(piece, key=lambda c: rank[c])
            close = [c for c in piece if variance[c] <= variance[best] + 0.1 * tau]
            chosen = min(close, key=lambda c: (speed[c], rank[c]))
            span = [[min(candidates[c][k] for c in piece), max(candidates[c][k] for c in piece)] for k in range(n)]
            out.append((candidates[chosen], variance[chosen], span))
    return out


@given(
    data=st.data(),
    n_demos=st.sampled_from([2, 4]),
    dims=st.integers(1, 3),
    spread=st.sampled_from([2, 3]),
    time_scale=st.sampled_from([None, 0.0]),
    window=st.sampled_from([0.02, 0.3]),
)
def test_search_rips_equals_a_naive_reference_of_steps_1_to_3(data: st.DataObject, n_demos: int, dims: int,
                                                             spread: int, time_scale: float | None,
                                                             window: float) -> None:
    sizes = data.draw(st.lists(st.sampled_from([2, 3, 5, 9, 17]), min_size=n_demos, max_size=n_demos))
    features = [np.array(data.draw(st.lists(st.lists(st.integers(0, 4), min_size=dims, max_size=dims),
                                            min_size=n, max_size=n)), dtype=float) / 256 for n in sizes]
    tau = (spread / 256) ** 2
    anchor = data.draw(st.integers(0, n_demos - 1))
    expected = naive_rips(features, tau, anchor=anchor, window=window, time_scale=time_scale)
    found = rip_search.search_rips(features, tau, anchor=anchor, window=window, time_scale=time_scale)
    assert [(r.sample_indices.tolist(), r.variance, r.span.tolist()) for r in found] == expected


@given(data=st.data(), n_demos=st.sampled_from([2, 4]), spread=st.sampled_from([2, 3, 4]),
       time_scale=st.sampled_from([None, 0.0]))
def test_search_rips_equals_the_naive_reference_along_one_shared_path(data: st.DataObject, n_demos: int,
                                                                     spread: int, time_scale: float | None) -> None:
    """Long runs (every demonstration on one path, a sample or two apart): variance profiles with several
    minima and saddles, where step 3's persistence rule decides."""
    path = np.cumsum(np.array(data.draw(st.lists(st.lists(st.integers(-2, 2), min_size=2, max_size=2),
                                                 min_size=17, max_size=17))), axis=0)
    features = [(path + np.array(data.draw(st.lists(st.lists(st.integers(-2, 2), min_size=2, max_size=2),
                                                    min_size=17, max_size=17)))) / 256 for _ in range(n_demos)]
    tau = (spread / 256) ** 2
    expected = naive_rips(features, tau, time_scale=time_scale)
    found = rip_search.search_rips(features, tau, time_scale=time_scale)
    assert [(r.sample_indices.tolist(), r.variance, r.span.tolist()) for r in found] == expected


def test_the_naive_reference_on_a_case_worked_by_hand() -> None:
    """The reference itself, on a case worked by hand (window 1 sample, stay radius 2/256): a dwells at
    both ends, b moves steadily; the candidates [0,0] [1,0] | [2,2] | [3,4] [4,4] make three runs (b
    jumps 2 samples between them, and its box over the jump is 2 sqrt(2)/256 wide); of equal spreads
    the one where the demonstrations move least represents its run: [0,0] (a at rest, b's step
    sqrt(2)/256) over [1,0], and [4,4] (a at rest) over [3,4]."""
    a = np.array([[0, 0], [0, 0], [2, 2], [4, 4], [4, 4]], dtype=float) / 256
    b = np.array([[0, 0], [1, 1], [2, 2], [3, 3], [4, 4]], dtype=float) / 256
    found = naive_rips([a, b], (1 / 256) ** 2, time_scale=0.0)
    assert found == [([0, 0], 0.0, [[0, 1], [0, 0]]), ([2, 2], 0.0, [[2, 2], [2, 2]]),
                     ([4, 4], 0.0, [[3, 4], [4, 4]])]
    assert [(r.sample_indices.tolist(), r.span.tolist()) for r in rip_search.search_rips([a, b], (1 / 256) ** 2,
                                                                                         time_scale=0.0)] == \
        [(tup, span) for tup, _, span in found]


def test_representatives_satisfy_the_rule_independently(rng: np.random.Generator) -> None:
    """Each tuple is in S (eq. 5 by numpy's var), anchored (step 1 by an independent argmin) and inside
    its span."""
    features, _ = planted_features(rng, [300, 280, 320, 260], [np.array([0.01, 0.0, 0.02])], dwell=12)
    tau = (2e-3) ** 2
    scale = rip_search.TIME_SCALE_FACTOR * np.sqrt(tau)
    found = rip_search.search_rips(features, tau)
    assert found
    for r in found:
        points = np.array([x[i] for x, i in zip(features, r.sample_indices, strict=True)])
        assert r.variance == pytest.approx(np.var(points, axis=0).sum(), rel=1e-12)
        assert r.variance < tau
        np.testing.assert_allclose(r.mean, points.mean(axis=0), rtol=0, atol=1e-15)
        t = r.sample_indices[0] / (len(features[0]) - 1)
        for k in range(1, 4):
            assert r.sample_indices[k] == space_time_nearest(features[k], features[0][r.sample_indices[0]], t,
                                                             scale)
        assert np.all(r.span[:, 0] <= r.sample_indices) and np.all(r.sample_indices <= r.span[:, 1])


def test_every_tuple_of_the_papers_set_has_a_close_candidate(rng: np.random.Generator) -> None:
    """The stated recall bound (time_scale = 0): T in S -> sigma^2(A(T_a)) <= sigma^2(T) + |x_a - mu|^2;
    so a tuple of the paper's set whose bound is below tau has its anchor sample inside a RIP that
    search_rips returns (its candidate A(T_a) joins a piece, whose span covers it)."""
    features, _ = planted_features(rng, [25, 22, 24], [np.array([0.0, 0.01, 0.0])], dwell=3, noise=1e-3)
    tau = (3e-3) ** 2
    grid = np.stack(np.meshgrid(*[np.arange(len(x)) for x in features], indexing="ij"), -1).reshape(-1, 3)
    points = np.stack([features[k][grid[:, k]] for k in range(3)], axis=1)
    variance = np.var(points, axis=1).sum(axis=1)
    members = grid[variance < tau]
    assert len(members) > 10
    found = rip_search.search_rips(features, tau, time_scale=0.0)
    assert found
    covered = 0
    for tup in members:
        anchor_point = features[0][tup[0]]
        candidate = [tup[0]] + [space_time_nearest(features[k], anchor_point, 0.0, 0.0) for k in (1, 2)]
        pts = np.array([features[k][candidate[k]] for k in range(3)])
        own = np.array([features[k][tup[k]] for k in range(3)])
        bound = np.var(own, axis=0).sum() + np.sum((anchor_point - own.mean(axis=0)) ** 2)
        assert np.var(pts, axis=0).sum() <= bound + 1e-18
        if bound < tau * (1 - 1e-9):  # the candidate is in S: some RIP's piece holds it
            assert any(r.span[0, 0] <= tup[0] <= r.span[0, 1] for r in found), tup
            covered += 1
    assert covered > 0
    for r in found:  # and what search_rips returns is in the paper's set S (eq. 5)
        pts = np.array([features[k][r.sample_indices[k]] for k in range(3)])
        assert np.var(pts, axis=0).sum() < tau


def test_a_dwell_longer_than_the_window_is_one_rip(rng: np.random.Generator) -> None:
    sizes = [400, 420, 380]
    features = [smooth_walk(rng, n) for n in sizes]
    point = np.array([0.01, 0.02, -0.01])
    for x in features:  # a 60-sample dwell, three times the 2 % window, with sensor noise
        x[150:210] = point + rng.normal(scale=3e-4, size=(60, 3))
    found = rip_search.search_rips(features, (2e-3) ** 2)
    in_dwell = [r for r in found if all(150 <= i < 210 for i in r.sample_indices)]
    assert len(in_dwell) == 1
    assert np.all(in_dwell[0].span[:, 0] <= 165) and np.all(in_dwell[0].span[:, 1] >= 195)  # most of it


def dip_features(rng: np.random.Generator, n: int = 4) -> list[np.ndarray]:
    """Into a cup and out again: a precise point above the cup passed twice, a loose bottom between."""
    features = []
    top = np.array([0.0, 0.0, 0.06])
    for _ in range(n):
        bottom = np.r_[rng.uniform(-0.006, 0.006, 2), 0.0]
        pieces = [minimum_jerk(rng.uniform(-0.1, 0.1, 3) + [0, 0, 0.1], top, int(rng.integers(60, 90))),
                  minimum_jerk(top, bottom, int(rng.integers(40, 60))),
                  np.repeat(bottom[None], int(rng.integers(20, 40)), axis=0),
                  minimum_jerk(bottom, top, int(rng.integers(40, 60))),
                  minimum_jerk(top, rng.uniform(-0.1, 0.1, 3) + [0, 0, 0.1], int(rng.integers(60, 90)))]
        features.append(np.vstack(pieces) + rng.normal(scale=2e-4, size=(sum(map(len, pieces)), 3)))
    return features


def test_two_passes_over_one_place_stay_apart(rng: np.random.Generator) -> None:
    """Down into a cup and up again are two moments: step 1's time term keeps tuples from mixing them
    (space alone, time_scale = 0, mixes them in most tuples)."""
    counts = {None: [0, 0], 0.0: [0, 0]}  # time_scale -> [representatives, mixing down and up]
    for _ in range(8):
        features = dip_features(rng)
        bottoms = [np.flatnonzero(x[:, 2] < 1e-3)[[0, -1]] for x in features]
        for time_scale, count in counts.items():
            for r in rip_search.search_rips(features, (2e-3) ** 2, time_scale=time_scale):
                passes = {"down" if i < lo else "up" if i > hi else "bottom"
                          for (lo, hi), i in zip(bottoms, r.sample_indices, strict=True)}
                count[0] += 1
                count[1] += len(passes) > 1
    (total, mixed), (total_space, mixed_space) = counts[None], counts[0.0]
    assert 8 * 2 <= total <= 8 * 3 and mixed <= 0.15 * total  # about one RIP per pass
    assert mixed_space > 0.5 * total_space


def test_brute_force_refuses_too_many_tuples() -> None:
    features = [np.zeros((200, 2)), np.zeros((200, 2)), np.zeros((200, 2))]
    with pytest.raises(DataError, match=r"at most 2000000 tuples - got 8e\+06 \(200 x 200 x 200\)"):
        rip_search.search_brute_force(features, 1e-6)


@pytest.mark.parametrize(("features", "threshold", "message"), [
    ([np.zeros((3, 2))], 1e-6, "needs >= 2 demonstrations - got 1"),
    ([np.zeros((3, 2)), np.zeros((3, 3))], 1e-6, r"one D - got \(3, 2\), \(3, 3\)"),
    ([np.zeros((3, 2)), np.zeros((0, 2))], 1e-6, "non-empty"),
    ([np.zeros((3, 2)), np.full((3, 2), np.nan)], 1e-6, "must be finite"),
    ([np.zeros((3, 2)), np.zeros((3, 2))], 0.0, "positive variance"),
])
def test_search_rejects_bad_input(features: list[np.ndarray], threshold: float, message: str) -> None:
    with pytest.raises(DataError, match=message):
        rip_search.search_rips(features, threshold)
    with pytest.raises(DataError, match=message):
        rip_search.search_brute_force(features, threshold)


def test_search_rejects_bad_options() -> None:
    features = [np.zeros((3, 2)), np.zeros((3, 2))]
    with pytest.raises(DataError, match="time_scale must be finite and >= 0 - got -1.0"):
        rip_search.search_rips(features, 1e-6, time_scale=-1.0)
    with pytest.raises(DataError, match="anchor must index a demonstration - got 2 of 2"):
        rip_search.search_rips(features, 1e-6, anchor=2)


def test_fast_search_on_six_demos_of_2000_samples_finishes(rng: np.random.Generator) -> None:
    milestones = [np.array([0.03, 0.0, 0.0]), np.array([-0.02, 0.04, 0.01])]
    features, starts = planted_features(rng, [2000] * 6, milestones, dwell=40)
    found = rip_search.search_rips(features, (2e-3) ** 2)
    for m in range(2):
        assert any(all(starts[k][m] <= r.sample_indices[k] < starts[k][m] + 40 for k in range(6))
                   for r in found)


# --- templates and the RIP value ------------------------------------------------------------------------


def test_workspace_size_and_threshold() -> None:
    fid = {"a": FiducialTrack.fixed([0.0, 0.0])}
    demos = [Demonstration(np.array([0.0, 1.0]), np.array([[0.0, 0.0], [0.3, 0.1]]), fid),
             Demonstration(np.array([0.0, 1.0]), np.array([[-0.1, 0.0], [0.2, 0.4]]), fid)]
    assert rip_search.workspace_size(demos) == pytest.approx(np.hypot(0.4, 0.4))
    assert rip_search.rip_threshold(demos, 0.01) == pytest.approx((0.01 * np.hypot(0.4, 0.4)) ** 2)
    with pytest.raises(DataError, match="positive fraction"):
        rip_search.rip_threshold(demos, 0.0)


@pytest.mark.parametrize("dims", [2, 3])
def test_pair_frame_puts_ref1_at_the_mean_length(rng: np.random.Generator, dims: int) -> None:
    a0, b0, a1 = rng.normal(size=dims), rng.normal(size=dims), rng.normal(size=dims)
    track_a = FiducialTrack(times=np.array([0.0, 0.5]), positions=np.vstack([a0, a1]))  # ref1 moves
    track_b = FiducialTrack.fixed(b0)
    times = np.linspace(0.0, 1.0, 11)
    ref1 = track_a.at(times)
    K = 0.3
    positions = b0 + (ref1 - b0) * (1 + K)  # the eq. 1 point, wherever ref1 is
    demo = Demonstration(times, positions, {"a": track_a, "b": track_b})
    x = rip_search.template_features(demo, rips.PAIR, ("a", "b"), length=2.0)
    np.testing.assert_allclose(x, np.tile(np.r_[2.0 * (1 + K), np.zeros(dims - 1)], (11, 1)), atol=1e-12)
    own = rip_search.template_features(demo, rips.PAIR, ("a", "b"))
    np.testing.assert_allclose(own[:, 0], np.linalg.norm(ref1 - b0, axis=1) * (1 + K))
    np.testing.assert_allclose(rip_search.template_features(demo, rips.DISPLACEMENT, ("b",)), positions - b0)


@given(
    ref1=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    ref2=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    K=st.floats(-2, 2),
    lateral=st.lists(st.floats(-0.2, 0.2), min_size=2, max_size=2),
)
def test_pair_locate_round_trips_through_the_frame(ref1: list[float], ref2: list[float], K: float,
                                                   lateral: list[float]) -> None:
    """locate() then the pair frame gives back (|d| (1 + K), lateral): offsets off the line included."""
    ref1_, ref2_ = np.array(ref1), np.array(ref2)
    direction = ref1_ - ref2_
    if np.linalg.norm(direction) < 1e-3 or np.linalg.norm(direction[:2]) < 1e-4 * np.linalg.norm(direction):
        return  # (near-)coincident, or within 1e-4 rad of vertical where frames' roll loses precision
    rip = rip_search.RelationalInterestPoint(
        kind=rips.PAIR, fiducials=("p", "q"), sample_indices=[0, 0], times=[0.0, 0.0],
        normalised_times=[0.0, 0.0], offset=[0.5 * (1 + K), *lateral], K=K, spread=0.0)
    point = rip.locate({"p": ref1_, "q": ref2_})
    back = rotation_onto_x(direction) @ (point - ref2_)
    np.testing.assert_allclose(back, [np.linalg.norm(direction) * (1 + K), *lateral], atol=1e-9)


def moving_fiducial_demos(rng: np.random.Generator, offset: np.ndarray) -> list[Demonstration]:
    """The cup is moved at t = 0.4 s; later the stylus dwells at a fixed offset from where it now is."""
    demos = []
    for _ in range(3):
        cup0, cup1 = rng.uniform(-0.1, 0.1, 3), rng.uniform(-0.1, 0.1, 3)
        start = rng.uniform(-0.1, 0.1, 3)
        target = cup1 + offset + rng.normal(scale=3e-4, size=3)
        pieces = [minimum_jerk(start, rng.uniform(-0.1, 0.1, 3), int(rng.integers(250, 350))),
                  np.empty((0, 3))]
        pieces[1] = minimum_jerk(pieces[0][-1], target, int(rng.integers(150, 250)))
        pieces += [np.repeat(target[None], int(rng.integers(100, 150)), axis=0),
                   minimum_jerk(target, rng.uniform(-0.1, 0.1, 3), int(rng.integers(150, 250)))]
        cup = FiducialTrack(times=np.array([0.0, 0.4]), positions=np.vstack([cup0, cup1]))
        demos.append(demonstration(pieces, {"cup": cup, "start": FiducialTrack.fixed(start)}, rng))
    return demos


def test_dwell_relative_to_a_moving_fiducial_is_found_and_located(rng: np.random.Generator) -> None:
    offset = np.array([0.0, 0.01, 0.03])
    demos = moving_fiducial_demos(rng, offset)
    found = [r for r in rip_search.extract_rips(demos, kinds=("displacement",)) if r.fiducials == ("cup",)]
    best = min(found, key=lambda r: r.spread)
    np.testing.assert_allclose(best.offset, offset, atol=1e-3)
    assert best.spread < 1e-3 and best.K is None
    assert np.all(best.times > 0.4)
    np.testing.assert_allclose(best.locate({"cup": np.array([0.2, 0.0, 0.1])}), [0.2, 0.0, 0.1] + offset,
                               atol=1e-3)
    assert best.time_variance == pytest.approx(np.var(best.normalised_times))


def pair_demos(rng: np.random.Generator, K: float, n: int = 3) -> list[Demonstration]:
    """Fiducials at random places and distances; each demonstration dwells at eq. 1's point."""
    demos = []
    for _ in range(n):
        cup = rng.uniform(-0.1, 0.1, 3)
        paper = cup + rotation_onto_x(rng.normal(size=3)).T @ [rng.uniform(0.15, 0.3), 0, 0]
        target = paper + (cup - paper) * (1 + K) + rng.normal(scale=3e-4, size=3)
        start = rng.uniform(-0.2, 0.2, 3)
        pieces = [minimum_jerk(start, target, int(rng.integers(200, 300))),
                  np.repeat(target[None], int(rng.integers(60, 120)), axis=0),
                  minimum_jerk(target, rng.uniform(-0.2, 0.2, 3), int(rng.integers(200, 300)))]
        fids = {"cup": FiducialTrack.fixed(cup), "paper": FiducialTrack.fixed(paper),
                "start": FiducialTrack.fixed(start)}
        demos.append(demonstration(pieces, fids, rng))
    return demos


@pytest.mark.parametrize("K", [-0.4, 0.3])
def test_point_on_the_line_of_two_fiducials_recovers_K(rng: np.random.Generator, K: float) -> None:
    demos = pair_demos(rng, K)
    found = [r for r in rip_search.extract_rips(demos) if r.fiducials == ("cup", "paper")]
    best = min(found, key=lambda r: r.spread)
    assert best.kind == rips.PAIR
    assert best.K == pytest.approx(K, abs=0.01)
    assert np.linalg.norm(best.offset[1:]) < 1e-3
    scene = {"cup": np.array([0.3, 0.1, 0.0]), "paper": np.array([0.0, 0.1, 0.0])}
    np.testing.assert_allclose(best.locate(scene), [0.3 * (1 + K), 0.1, 0.0], atol=2e-3)
    # no single fiducial explains the point: the displacement templates find nothing this precise there
    moment = [r for r in rip_search.extract_rips(demos, kinds=("displacement",))
              if culling.same_moment(r, best) and r.fiducials != ("start",)]
    assert all(r.spread > 3 * best.spread for r in moment)


def line_demos(rng: np.random.Generator, n: int = 4, bow: float = 0.008) -> list[Demonstration]:
    """Every demonstration draws a 10 cm line on the paper: ends within ~0.5 mm, middle bowed +-bow."""
    demos = []
    bows = np.linspace(-bow, bow, n)
    rng.shuffle(bows)
    for b in bows:
        paper = np.r_[rng.uniform(-0.1, 0.1, 2), 0.0]
        start = rng.uniform(-0.15, 0.15, 3) + [0, 0, 0.1]
        a = paper + [-0.05, 0, 0] + np.r_[rng.normal(scale=3e-4, size=2), 0]
        e = paper + [0.05, 0, 0] + np.r_[rng.normal(scale=3e-4, size=2), 0]
        s = np.linspace(0, 1, int(rng.integers(300, 400)))
        line = a + np.outer(s, e - a) + np.outer(np.sin(np.pi * s), [0, b, 0])
        hover = a + np.r_[rng.uniform(-0.02, 0.02, 2), 0.03]  # the brush comes down from anywhere
        pieces = [minimum_jerk(start, hover, int(rng.integers(200, 300))),
                  minimum_jerk(hover, a, 60), line,
                  minimum_jerk(e, e + np.r_[rng.uniform(-0.03, 0.03, 2), 0.05], int(rng.integers(100, 200)))]
        demos.append(demonstration(pieces, {"paper": FiducialTrack.fixed(paper),
                                            "start": FiducialTrack.fixed(start)}, rng))
    return demos


def test_a_drawn_line_gives_rips_at_its_ends_only(rng: np.random.Generator) -> None:
    demos = line_demos(rng)
    fraction = 2.5e-3 / rip_search.workspace_size(demos)  # sqrt(tau) = 2.5 mm; the bow spreads ~5 mm
    found = [r for r in rip_search.extract_rips(demos, threshold_fraction=fraction, kinds=("displacement",))
             if r.fiducials == ("paper",) and abs(r.offset[2]) < 2e-3]  # on the paper
    x = sorted(r.offset[0] for r in found)
    assert x and x[0] < -0.045 and x[-1] > 0.045
    assert all(abs(v) > 0.035 for v in x)  # nothing in the middle of the line


def test_the_line_drawing_scenario_gives_its_milestones(rng: np.random.Generator) -> None:
    """ripcli.simulate.scenarios' task: the start (a dwell), the hover over the cup on the way in, the dip's
    bottom in the ink, the hover on the way out, the line's start and end (each to ~1 mm), in order.
    At most one other kept RIP, and only a marginal one (a chance agreement near the tolerance)."""
    demos = [scenarios.synthesise(rng=rng, rate=250.0) for _ in range(8)]
    kept = culling.cull_rips(rip_search.extract_rips(demos)).kept
    g = scenarios.LineDrawingGeometry()
    scenes = [{name: track.initial for name, track in d.fiducials.items()} for d in demos]
    hover = np.array([0.0, 0.0, g.rim + g.hover_height])
    milestones = [lambda s: s["start"], lambda s: s["ink_cup"] + hover,
                  lambda s: s["ink_cup"] + [0.0, 0.0, g.dip_height], lambda s: s["ink_cup"] + hover,
                  lambda s: s["paper"] + np.r_[g.line_start, 0.0],
                  lambda s: s["paper"] + np.r_[g.line_end, 0.0]]
    found, extra = 0, []
    for rip in kept:  # located in every demonstration's own scene, each RIP is at the next milestone
        if found < len(milestones) and all(np.linalg.norm(rip.locate(s) - milestones[found](s)) < 3e-3
                                           for s in scenes):
            found += 1
            assert rip.spread < 1.5e-3
        else:
            extra.append(rip)
    assert found == len(milestones)
    tolerance = np.sqrt(rip_search.rip_threshold(demos))
    assert len(extra) <= 1 and all(rip.spread > 0.5 * tolerance for rip in extra)


def test_extract_maps_decimated_indices_to_original_samples(rng: np.random.Generator) -> None:
    demos = pair_demos(rng, 0.3)
    full = [r for r in rip_search.extract_rips(demos, max_samples=10_000) if r.fiducials == ("cup", "paper")]
    coarse = [r for r in rip_search.extract_rips(demos, max_samples=150) if r.fiducials == ("cup", "paper")]
    a, b = min(full, key=lambda r: r.spread), min(coarse, key=lambda r: r.spread)
    assert b.K == pytest.approx(a.K, abs=0.005)
    for demo, i in zip(demos, b.sample_indices, strict=True):
        assert 0 <= i < demo.n_samples
    np.testing.assert_array_equal(b.times, [d.times[i] for d, i in zip(demos, b.sample_indices, strict=True)])
    np.testing.assert_allclose(b.normalised_times, b.times / [d.duration for d in demos])


def test_pair_of_coincident_fiducials_is_skipped(rng: np.random.Generator) -> None:
    demos = pair_demos(rng, 0.3, n=2)
    demos = [Demonstration(d.times, d.positions, {**d.fiducials, "lid": d.fiducials["cup"]}) for d in demos]
    found = rip_search.extract_rips(demos)
    assert not [r for r in found if r.fiducials == ("cup", "lid")]
    assert [r for r in found if r.fiducials == ("cup", "paper")]


def test_the_core_module_imports_no_shell() -> None:
    code = "import sys, ripcli.core.rips; print(','.join(m for m in ('click', 'rich') if m in sys.modules))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == ""


def test_extract_rejects_mismatched_fiducials(rng: np.random.Generator) -> None:
    demos = pair_demos(rng, 0.3, n=2)
    other = Demonstration(demos[1].times, demos[1].positions, {"cup": demos[1].fiducials["cup"]})
    with pytest.raises(DataError, match="demonstration 1 - must have fiducials cup, paper, start - has cup"):
        rip_search.extract_rips([demos[0], other])


# --- culling (section 2.1.2) ------------------------------------------------------------------------------


def rip_at(indices: list[int], durations: list[float], kind: str = rips.DISPLACEMENT,
           fiducials: tuple[str, ...] = ("cup",), spread: float = 1e-3,
           spans: list[list[float]] | None = None) -> rip_search.RelationalInterestPoint:
    """A RIP at sample indices, 1 sample per second."""
    times = np.array(indices, dtype=float)
    return rip_search.RelationalInterestPoint(
        kind=kind, fiducials=fiducials, sample_indices=indices, times=times,
        normalised_times=times / durations, offset=np.zeros(3), K=None if kind == rips.DISPLACEMENT else 0.1,
        spread=spread, normalised_spans=None if spans is None else np.array(spans))


TABLE_1 = [[223, 221, 158], [248, 186, 123], [315, 98, 109], [319, 90, 103], [457, 401, 252]]


def test_table_1_contradiction_drops_the_weaker() -> None:
    durations = [500.0, 450.0, 300.0]
    candidates = [rip_at(row, durations) for row in TABLE_1]
    assert candidates[0].time_variance < candidates[1].time_variance  # RIP 1 is the stronger here
    result = culling.cull_rips(candidates)
    reasons = [v.reason for v in result.verdicts]
    assert reasons[1] == "contradicts order of candidate #0"
    assert reasons[0] == "kept" and reasons[4] == "kept"
    assert reasons[2] == reasons[3] == "contradicts order of candidate #0"
    assert [tuple(r.sample_indices) for r in result.kept] == [(223, 221, 158), (457, 401, 252)]
    assert [v.rip for v in result.verdicts] == candidates


def test_table_1_with_other_durations_drops_the_other() -> None:
    durations = [560.0, 380.0, 240.0]
    candidates = [rip_at(row, durations) for row in TABLE_1[:2]]
    assert candidates[1].time_variance < candidates[0].time_variance  # now RIP 2 is the stronger
    result = culling.cull_rips(candidates)
    assert [v.reason for v in result.verdicts] == ["contradicts order of candidate #1", "kept"]


def test_rips_3_and_4_of_table_1_are_one_moment_when_found_by_two_templates() -> None:
    durations = [500.0, 450.0, 300.0]  # 4/500, 8/450 and 6/300 apart: within the 2 % window
    third = rip_at(TABLE_1[2], durations)
    fourth = rip_at(TABLE_1[3], durations, kind=rips.PAIR, fiducials=("cup", "paper"))
    assert culling.same_moment(third, fourth)
    assert culling.cull_rips([third, fourth]).verdicts[1].reason == (
        "duplicate of candidate #0 (same moment via fiducial cup)")
    same_template = culling.cull_rips([third, rip_at(TABLE_1[3], durations)])
    assert same_template.verdicts[1].reason == "contradicts order of candidate #0"  # one template: two visits


def test_duplicates_prefer_displacement_then_lower_spread() -> None:
    durations = [1000.0, 1000.0, 1000.0]
    pair = rip_at([100, 200, 300], durations, kind=rips.PAIR, fiducials=("cup", "paper"), spread=1e-4)
    wide = rip_at([105, 195, 300], durations, fiducials=("paper",), spread=9e-4)
    tight = rip_at([102, 205, 301], durations, fiducials=("cup",), spread=5e-4)
    result = culling.cull_rips([pair, wide, tight])
    assert [v.reason for v in result.verdicts] == [
        "duplicate of candidate #2 (same moment via fiducial cup)",
        "duplicate of candidate #2 (same moment via fiducial cup)",
        "kept",
    ]
    assert result.kept == (tight,)


def test_same_moment_uses_the_spans_of_a_long_dwell() -> None:
    durations = [1000.0, 1000.0]
    spans = [[0.10, 0.30], [0.40, 0.60]]  # a dwell covering 20 % of each demonstration
    dwell = rip_at([110, 590], durations, spans=spans)
    other = rip_at([290, 410], durations, kind=rips.PAIR, fiducials=("cup", "paper"))
    assert culling.same_moment(dwell, other)
    assert not culling.same_moment(rip_at([110, 590], durations), other)
    assert culling.cull_rips([dwell, other]).verdicts[1].reason.startswith("duplicate of candidate #0")


def test_an_equal_sample_is_a_contradiction_unless_the_same_moment() -> None:
    durations = [1000.0, 1000.0, 1000.0]
    a = rip_at([100, 200, 300], durations)
    b = rip_at([100, 600, 700], durations, fiducials=("paper",))
    assert culling.contradicts(a, b) and not culling.same_moment(a, b)
    assert sum(v.kept for v in culling.cull_rips([a, b]).verdicts) == 1


def test_kept_rips_are_in_one_order_in_every_demonstration(rng: np.random.Generator) -> None:
    durations = [1000.0, 900.0, 1100.0]
    candidates = [rip_at([int(v) for v in rng.integers(0, 900, size=3)], durations,
                         fiducials=(f"f{i}",)) for i in range(40)]
    result = culling.cull_rips(candidates)
    assert len(result.verdicts) == 40 and result.kept
    order = np.array([r.sample_indices for r in result.kept])
    assert np.all(np.diff(order, axis=0) > 0)
    accepted = {id(r) for r in result.kept}
    assert all(v.kept == (id(v.rip) in accepted) for v in result.verdicts)


def test_extract_then_cull_on_a_line_drawing(rng: np.random.Generator) -> None:
    demos = line_demos(rng, n=3)
    candidates = rip_search.extract_rips(demos)
    result = culling.cull_rips(candidates)
    assert len(result.verdicts) == len(candidates) and result.kept
    order = np.array([r.sample_indices for r in result.kept])
    assert np.all(np.diff(order, axis=0) > 0)
    for v in result.verdicts:
        culled = ("contradicts order of candidate #", "duplicate of candidate #")
        assert v.reason == "kept" or v.reason.startswith(culled)


def stacked_pair_demos(rng: np.random.Generator, n: int = 4) -> tuple[list[Demonstration], np.ndarray]:
    """A shelf 0.3 m above a table, tilted by up to 1 degree in a random azimuth per demonstration; each
    demonstration dwells 4 cm to the world +x side of the pair's midpoint. Returns the demos and the
    lateral offset in world axes."""
    beside = np.array([0.04, 0.0, 0.0])
    demos = []
    for _ in range(n):
        table = rng.uniform(-0.1, 0.1, 3)
        tilt, azimuth = np.radians(rng.uniform(0.2, 1.0)), rng.uniform(0, 2 * np.pi)
        up = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)])
        shelf = table + 0.3 * up
        target = table + 0.5 * (shelf - table) + beside + rng.normal(scale=2e-4, size=3)
        start = table + rng.uniform(-0.2, 0.2, 3)
        pieces = [minimum_jerk(start, target, int(rng.integers(200, 300))),
                  np.repeat(target[None], int(rng.integers(60, 120)), axis=0),
                  minimum_jerk(target, start, int(rng.integers(200, 300)))]
        fids = {"shelf": FiducialTrack.fixed(shelf), "table": FiducialTrack.fixed(table),
                "start": FiducialTrack.fixed(start)}
        demos.append(demonstration(pieces, fids, rng))
    return demos, beside


def test_a_vertical_pair_gets_a_well_conditioned_frame(rng: np.random.Generator) -> None:
    demos, beside = stacked_pair_demos(rng)
    reference = rips.pair_reference(demos, "shelf", "table")
    np.testing.assert_array_equal(reference, [1.0, 0.0, 0.0])  # within 15 degrees of vertical: world +x
    dwell = [int(np.argmin(np.linalg.norm(np.diff(d.positions, axis=0), axis=1)[250:])) + 250 for d in demos]

    def laterals(ref):
        return np.array([rip_search.template_features(d, rips.PAIR, ("shelf", "table"), reference=ref)[i, 1:]
                         for d, i in zip(demos, dwell, strict=True)])
    # world up (the rule before model format 1.4) turns the lateral axes with the tilt's azimuth
    assert np.ptp(laterals(None), axis=0).max() > 0.02
    assert np.ptp(laterals(reference), axis=0).max() < 2e-3
    found = [r for r in rip_search.extract_rips(demos) if r.fiducials == ("shelf", "table")]
    best = min(found, key=lambda r: r.spread)
    assert best.spread < 2e-3 and best.K == pytest.approx(-0.5, abs=0.02)
    np.testing.assert_array_equal(best.reference, reference)
    scene = {"shelf": np.array([0.2, 0.1, 0.45]), "table": np.array([0.2, 0.1, 0.05])}  # exactly vertical
    np.testing.assert_allclose(best.locate(scene), [0.2, 0.1, 0.25] + beside, atol=3e-3)
    from ripcli.characterise.entry import model_rip  # the model's copy keeps the reference, and so the location

    np.testing.assert_array_equal(model_rip(best, demos).locate(scene), best.locate(scene))


def test_a_horizontal_pair_keeps_world_up_and_2d_pairs_have_no_reference(rng: np.random.Generator) -> None:
    demos, _ = stacked_pair_demos(rng)
    swap = [2, 1, 0]  # world z <-> x: the same demonstrations with the pair lying along x

    def mapped(d: Demonstration, columns: list[int]) -> Demonstration:
        return Demonstration(d.times, d.positions[:, columns],
                             {k: FiducialTrack.fixed(v.initial[columns]) for k, v in d.fiducials.items()})
    assert rips.pair_reference([mapped(d, swap) for d in demos], "shelf", "table") is None  # world up, as before
    assert rips.pair_reference([mapped(d, [0, 2]) for d in demos], "shelf", "table") is None  # 2-D: no roll
    with pytest.raises(ValueError, match="only a 3-D pair RIP has a roll reference"):
        rips.check_pair_reference(rips.DISPLACEMENT, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="unit 3-vector"):
        rips.check_pair_reference(rips.PAIR, np.zeros(3), np.array([2.0, 0.0, 0.0]))


def _at(rip: rip_search.RelationalInterestPoint, positions: list, speeds: list) -> rip_search.RelationalInterestPoint:
    return rip_search.RelationalInterestPoint(**{**rip.__dict__, "positions": np.array(positions),
                                           "relative_speeds": np.array(speeds)})


def test_a_stop_elsewhere_in_a_shared_run_is_a_moment_of_its_own() -> None:
    durations = [1000.0, 1000.0]
    spans = [[0.30, 0.99], [0.32, 0.98]]  # one run of tuples along a path both demonstrations share
    approach = _at(rip_at([335, 330], durations, spans=spans), [[0.0, 0.0, 0.12], [0.1, 0.0, 0.12]], [0.9, 1.1])
    insertion = rip_at([713, 705], durations, kind=rips.PAIR, fiducials=("fixture", "start"))
    assert culling.same_moment(approach, insertion, radius=0.01)  # the insertion's place unknown: times alone
    resting = _at(insertion, [[0.0, 0.0, 0.0], [0.1, 0.0, 0.001]], [0.1, 0.2])  # stops 12 cm below
    assert not culling.same_moment(approach, resting, radius=0.01)
    assert culling.same_moment(approach, resting, radius=0.15)  # within the radius: one dwell
    assert culling.same_moment(approach, resting)  # radius inf: the rule of times alone
    passing = _at(insertion, [[0.0, 0.0, 0.0], [0.1, 0.0, 0.001]], [1.2, 1.6])  # passed in motion: the run's
    assert culling.same_moment(approach, passing, radius=0.01)
    assert culling.stops(resting) and not culling.stops(passing) and not culling.stops(insertion)
    assert [v.kept for v in culling.cull_rips([approach, resting], radius=0.01).verdicts] == [True, True]
    assert culling.cull_rips([approach, passing], radius=0.01).verdicts[1].reason.startswith(
        "duplicate of candidate #0")
    assert culling.same_place_radius(1e-4) == pytest.approx(rip_search.SAME_PLACE_SPREADS * 1e-2)


def test_speeds_against_a_closed_form() -> None:
    times = np.arange(2001) / 1000.0  # 1 kHz: 0.2 m/s along x for 1.5 s, then at rest
    x = 0.2 * np.minimum(times, 1.5)
    demo = Demonstration(times, np.column_stack([x, np.zeros_like(x), np.zeros_like(x)]), {})
    # a central difference of a line is exact; 3/4 of the samples move, so the median is the moving speed
    np.testing.assert_allclose(speeds_at(demo, [0, 100, 1400, 1800, 2000]), [0.2, 0.2, 0.2, 0.0, 0.0],
                               atol=1e-12)
    assert median_speed(demo) == pytest.approx(0.2, abs=1e-12)
    assert median_speed(Demonstration(times, np.zeros((len(times), 3)), {})) == 0.0


def insertion_demos(rng: np.random.Generator, n: int = 5) -> list[Demonstration]:
    """Start -> 12 cm above a fixture -> straight down into it -> out again, the fixture somewhere new each
    time: along the descent every demonstration shares the path relative to the fixture."""
    demos = []
    for _ in range(n):
        start = np.array([0.0, 0.0, 0.25]) + rng.normal(scale=0.02, size=3)
        fixture = np.array([0.35, 0.1, 0.02]) + rng.uniform(-0.08, 0.08, size=3) * [1, 1, 0]
        above, out = fixture + [0.0, 0.0, 0.12], fixture + [0.0, 0.0, 0.15]
        sizes = rng.integers(380, 460, size=4)
        pieces = [minimum_jerk(start, above, sizes[0]), minimum_jerk(above, fixture, sizes[1]),
                  np.repeat(fixture[None], sizes[2] // 4, axis=0), minimum_jerk(fixture, out, sizes[3])]
        demos.append(demonstration(pieces, {"start": FiducialTrack.fixed(start),
                                            "fixture": FiducialTrack.fixed(fixture)}, rng, noise=2e-4))
    return demos


def test_the_insertion_below_an_approach_is_not_culled_as_its_duplicate() -> None:
    demos = insertion_demos(np.random.default_rng(1))  # a draw where the times-only rule loses the insertion
    candidates = rip_search.extract_rips(demos)
    radius = culling.same_place_radius(rip_search.rip_threshold(demos))
    result = culling.cull_rips(candidates, radius=radius)

    def height(rip: rip_search.RelationalInterestPoint) -> float:  # above the fixture, mean over the demonstrations
        return round(float(np.mean([d.positions[i, 2] - d.fiducial_at("fixture")[i, 2]
                                    for d, i in zip(demos, rip.sample_indices, strict=True)])), 2)
    assert 0.0 in [height(rip) for rip in result.kept]  # the insertion itself
    for verdict in result.verdicts:  # a duplicate is one visit: the same time, the same place, or in motion
        if verdict.reason.startswith("duplicate"):
            twin = candidates[int(verdict.reason.split("#")[1].split()[0])]
            apart = np.linalg.norm(verdict.rip.positions - twin.positions, axis=1)
            close = np.abs(verdict.rip.normalised_times - twin.normalised_times) <= rip_search.DEFAULT_WINDOW
            assert np.all(close | (apart <= radius)) or not culling.stops(verdict.rip)
    old = culling.cull_rips(candidates)  # times alone: the descent's run made the insertion the approach's "moment"
    assert 0.0 not in [height(rip) for rip in old.kept]


def test_a_fiducial_that_moved_before_its_rip_is_reported() -> None:
    demos = insertion_demos(np.random.default_rng(1))
    kept = culling.cull_rips(rip_search.extract_rips(demos), radius=0.01).kept
    assert culling.moved_fiducials(demos, kept, 0.01) == {}  # nothing moves
    carried = []
    for demo in demos:  # the fixture is picked up 5 cm halfway through and put back 40 % later
        track, middle = demo.fiducials["fixture"], middle_of(demo)
        carried.append(Demonstration(demo.times, demo.positions, {**demo.fiducials, "fixture": FiducialTrack(
            times=np.array([0.0, middle, 1.4 * middle]),
            positions=track.initial + np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.0, 0.0]]))}))
    halfway = [r for r, rip in enumerate(kept) if "fixture" in rip.fiducials and all(
        middle_of(d) <= d.times[i] < 1.4 * middle_of(d) for d, i in zip(demos, rip.sample_indices, strict=True))]
    assert halfway, "no fixture RIP between the move and the return"
    moved = culling.moved_fiducials(carried, kept, 0.01)
    assert list(moved) == ["fixture"]
    assert moved["fixture"][0] == halfway and moved["fixture"][1] == pytest.approx(0.05)
    assert culling.moved_fiducials(carried, kept, 0.06) == {}
    from ripcli import characterise as pipeline  # characterise says so, once per fiducial

    with pytest.warns(RipcliWarning, match=r"fiducial 'fixture' had moved up to 50 mm .* RIP\(s\) ") as caught:
        pipeline.characterise(carried, pipeline.CharacteriseConfig(calibrate=False), rng=np.random.default_rng(0))
    assert sum("had moved" in str(w.message) for w in caught) == 1


def middle_of(demo: Demonstration) -> float:
    return float(demo.times[-1] / 2)


def test_a_rip_passed_in_transit_by_three_demonstrations_is_a_likely_chance_alignment() -> None:
    durations = [1000.0, 1000.0, 1000.0]
    places = [[0.0, 0.0, 0.1], [0.1, 0.0, 0.1], [0.2, 0.0, 0.1]]
    transit = _at(rip_at([140, 150, 130], durations, fiducials=("paper",)), places, [1.8, 2.5, 1.2])
    slow = _at(rip_at([700, 710, 690], durations, fiducials=("paper",)), places, [0.9, 1.1, 0.8])  # mean 0.93
    absorbed = rip_at([141, 151, 131], durations, kind=rips.PAIR, fiducials=("cup", "paper"))  # transit's moment
    assert culling.in_transit(transit) and not culling.in_transit(slow) and not culling.in_transit(absorbed)
    assert culling.chance_alignment(transit) and not culling.chance_alignment(transit, quorum=3)
    assert not culling.chance_alignment(slow) and not culling.chance_alignment(absorbed)  # speeds unknown: kept
    paper = culling.cull_rips([transit, slow, absorbed])  # the paper's culling: the pair is its duplicate
    assert [v.reason for v in paper.verdicts] == ["kept", "kept", "duplicate of candidate #0 (same moment via "
                                                                  "fiducial paper)"]
    quorum = culling.cull_rips([transit, slow, absorbed], transit_quorum=4)
    assert quorum.verdicts[0].reason == ("passed in transit (1.8x the median speed) by only 3 demonstrations: "
                                         "likely a chance alignment (4 or more keep it)")
    assert [v.kept for v in quorum.verdicts] == [False, True, True]  # dropped first, so it absorbs nothing
    assert quorum.kept == (absorbed, slow)
    four = _at(rip_at([140, 150, 130, 145], [1000.0] * 4, fiducials=("paper",)), [*places, places[0]],
               [1.8, 2.5, 1.2, 2.0])
    assert culling.cull_rips([four], transit_quorum=4).verdicts[0].kept  # enough demonstrations to tell


def via_point_demos(rng: np.random.Generator, n: int = 3) -> list[Demonstration]:
    """Start -> through a point 10 cm above an obstacle, in full motion -> a rest at the goal; the three
    fiducials move independently between demonstrations."""
    from scipy.interpolate import CubicSpline

    demos = []
    for _ in range(n):
        fiducials = {"start": [0.0, 0.0, 0.05], "goal": [0.5, 0.0, 0.05], "obstacle": [0.25, 0.0, 0.0]}
        fiducials = {k: np.array(v) + rng.uniform(-0.06, 0.06, 3) * [1, 1, 0] for k, v in fiducials.items()}
        duration = rng.uniform(2.5, 3.5)
        path = CubicSpline([0.0, duration * rng.uniform(0.45, 0.55), duration],
                           [fiducials["start"], fiducials["obstacle"] + [0, 0, 0.1], fiducials["goal"]],
                           bc_type="clamped")
        times = np.arange(0.0, duration + 1.0, 0.01)
        positions = path(np.minimum(times, duration)) + rng.normal(scale=1e-4, size=(len(times), 3))
        demos.append(Demonstration(times, positions, {k: FiducialTrack.fixed(v) for k, v in fiducials.items()}))
    return demos


def test_a_real_via_point_in_transit_is_kept_unless_a_quorum_is_asked_for() -> None:
    demos = via_point_demos(np.random.default_rng(3))
    candidates = rip_search.extract_rips(demos)
    radius = culling.same_place_radius(rip_search.rip_threshold(demos))

    def via(kept: tuple[rip_search.RelationalInterestPoint, ...]) -> list[rip_search.RelationalInterestPoint]:
        return [r for r in kept if r.fiducials == ("obstacle",) and np.linalg.norm(r.offset - [0, 0, 0.1]) < 0.01]
    kept = via(culling.cull_rips(candidates, radius=radius).kept)  # the paper's culling (and characterise's default)
    assert len(kept) == 1 and culling.in_transit(kept[0]) and culling.chance_alignment(kept[0])
    assert via(culling.cull_rips(candidates, radius=radius, transit_quorum=4).kept) == []
    more = via_point_demos(np.random.default_rng(3), n=4)  # four: kept either way
    assert len(via(culling.cull_rips(rip_search.extract_rips(more), radius=radius, transit_quorum=4).kept)) == 1
