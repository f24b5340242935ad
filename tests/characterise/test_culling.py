"""Culling (section 2.1.2), the rules beside the paper's order test: positions and stops in
``same_moment``, transit and the quorum, moved fiducials, the template preference and the report's
wording. Expected values are worked by hand from the definitions (docs/design.md, Culling)."""

from __future__ import annotations

import numpy as np
import pytest

from ripcli.characterise import culling, rip_search
from ripcli.core import rips
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.frames import OBJECT
from ripcli.errors import DataError


def rip(indices: list[int], *, kind: str = rips.DISPLACEMENT, fiducials: tuple[str, ...] = ("cup",),
        spread: float = 1e-3, spans: list[list[float]] | None = None, positions: list | None = None,
        speeds: list[float] | None = None, frame: str = rips.WORLD,
        durations: list[float] | None = None) -> rip_search.RelationalInterestPoint:
    """A RIP at sample indices, one sample per second, demonstrations of ``durations`` s."""
    times = np.array(indices, dtype=float)
    return rip_search.RelationalInterestPoint(
        kind=kind, fiducials=fiducials, sample_indices=indices, times=times,
        normalised_times=times / (durations or [1000.0] * len(indices)),
        offset=np.zeros(3), K=None if kind == rips.DISPLACEMENT else 0.1, spread=spread, frame=frame,
        normalised_spans=None if spans is None else np.array(spans),
        positions=None if positions is None else np.array(positions, dtype=float),
        relative_speeds=None if speeds is None else np.array(speeds, dtype=float))


def pair(indices: list[int], **kwargs) -> rip_search.RelationalInterestPoint:
    return rip(indices, kind=rips.PAIR, fiducials=("cup", "paper"), **kwargs)


# --- same_moment --------------------------------------------------------------------------------------------


def test_the_window_is_inclusive_and_every_demonstration_must_agree() -> None:
    a = rip([100, 500])
    assert culling.same_moment(a, pair([120, 480]))        # 0.02 apart in both: on the window
    assert not culling.same_moment(a, pair([121, 500]))    # 0.021 in one demonstration
    assert not culling.same_moment(a, pair([100, 521]))    # ... or in the other
    assert culling.same_moment(a, pair([130, 530]), window=0.03)
    assert not culling.same_moment(a, pair([130, 500]), window=0.029)


def test_a_time_inside_the_other_span_widened_by_the_window_is_the_same_moment() -> None:
    dwell = rip([200, 200], spans=[[0.10, 0.30], [0.10, 0.30]])
    # 0.08 and 0.32 lie within the span widened by 0.02; 0.079 and 0.321 do not
    assert culling.same_moment(dwell, pair([80, 320]))
    assert culling.same_moment(pair([80, 320]), dwell)      # symmetric
    assert not culling.same_moment(dwell, pair([79, 300]))
    assert not culling.same_moment(dwell, pair([300, 321]))


def test_a_stop_inside_a_span_farther_than_the_radius_is_its_own_milestone() -> None:
    span = [[0.10, 0.50], [0.10, 0.50]]
    descent = rip([150, 150], spans=span, positions=[[0, 0, 0], [0, 0, 0]], speeds=[2.0, 2.0])
    insertion = pair([400, 400], positions=[[0, 0, 0.1], [0, 0, 0.1]], speeds=[0.1, 0.2])  # stops 0.1 m away
    assert culling.same_moment(descent, insertion)                       # radius inf: times only
    assert culling.same_moment(descent, insertion, radius=0.1)           # not farther than 0.1 m
    assert not culling.same_moment(descent, insertion, radius=0.0999)
    passing = pair([400, 400], positions=[[0, 0, 0.1], [0, 0, 0.1]], speeds=[0.3, 0.3])  # 0.3 >= STOP_SHARE
    assert culling.same_moment(descent, passing, radius=0.05)
    # one demonstration apart is enough to make them two moments
    near_in_one = pair([400, 400], positions=[[0, 0, 0.01], [0, 0, 0.1]], speeds=[0.1, 0.1])
    assert not culling.same_moment(descent, near_in_one, radius=0.05)
    unknown = pair([400, 400], speeds=[0.1, 0.1])                         # positions unknown: times only
    assert culling.same_moment(descent, unknown, radius=0.05)
    # the same, seen from the other side (b inside a's span)
    assert not culling.same_moment(insertion, descent, radius=0.0999)


def test_stops_and_transit_are_decided_on_the_mean_relative_speed() -> None:
    assert culling.stops(rip([1, 2], speeds=[0.2, 0.29]))              # mean 0.245 < 0.25
    assert not culling.stops(rip([1, 2], speeds=[0.25, 0.25]))         # the bar is strict
    assert not culling.stops(rip([1, 2]))                              # unknown speeds
    assert culling.in_transit(rip([1, 2], speeds=[1.0, 1.0]))          # the bar is inclusive
    assert not culling.in_transit(rip([1, 2], speeds=[0.5, 1.49]))     # mean 0.995
    assert not culling.in_transit(rip([1, 2]))
    assert rips.STOP_SHARE == 0.25 and rips.TRANSIT_SHARE == 1.0 and rips.TRANSIT_QUORUM == 4


def test_chance_alignment_needs_transit_and_fewer_than_the_quorum() -> None:
    fast = rip([1, 2], speeds=[2.0, 2.0])
    assert culling.chance_alignment(fast)                 # 2 < 4 demonstrations
    assert culling.chance_alignment(fast, quorum=3)
    assert not culling.chance_alignment(fast, quorum=2)   # 2 is not fewer than 2
    assert not culling.chance_alignment(rip([1, 2], speeds=[0.5, 0.5]))
    assert not culling.chance_alignment(rip([1, 2]))


def test_same_place_radius_is_three_spreads_of_the_threshold() -> None:
    assert culling.same_place_radius(4e-6) == pytest.approx(3 * 2e-3)
    assert culling.same_place_radius(0.0) == 0.0


def test_contradicts_is_any_disagreement_or_an_equal_sample() -> None:
    assert not culling.contradicts(rip([1, 2, 3]), rip([4, 5, 6]))
    assert not culling.contradicts(rip([4, 5, 6]), rip([1, 2, 3]))
    assert culling.contradicts(rip([1, 5, 3]), rip([4, 2, 6]))
    assert culling.contradicts(rip([1, 2, 3]), rip([4, 2, 6]))
    assert culling.contradicts(rip([4, 5, 3]), rip([1, 2, 3]))


# --- moved fiducials -----------------------------------------------------------------------------------------


def demo_with_cup(moves: list[tuple[float, list[float]]]) -> Demonstration:
    times = np.arange(11, dtype=float)
    track = FiducialTrack(np.array([t for t, _ in moves]), np.array([p for _, p in moves], dtype=float))
    return Demonstration(times, np.zeros((11, 3)), {"cup": track, "paper": FiducialTrack.fixed([1.0, 0, 0])})


def test_moved_fiducials_names_the_rips_and_the_largest_move() -> None:
    demos = [demo_with_cup([(0, [0, 0, 0]), (5, [0.03, 0.04, 0])]),   # moved 0.05 m at t = 5
             demo_with_cup([(0, [0, 0, 0]), (3, [0, 0, 0.2])])]       # moved 0.2 m at t = 3
    early = rip([2, 2])                        # before either move
    late = rip([6, 4])                         # after both: 0.05 and 0.2
    only_first = rip([7, 1])                   # 0.05 in the first only
    on_paper = rip([9, 9], fiducials=("paper",))
    moved = culling.moved_fiducials(demos, [early, late, on_paper, only_first], radius=0.01)
    assert list(moved) == ["cup"]
    indices, largest = moved["cup"]
    assert indices == [1, 3] and largest == pytest.approx(0.2)
    moved = culling.moved_fiducials(demos, [early, only_first, late], radius=0.06)
    assert moved["cup"][0] == [2] and moved["cup"][1] == pytest.approx(0.2)
    assert culling.moved_fiducials(demos, [only_first], radius=0.05) == {}   # 0.05 is not farther than 0.05
    assert culling.moved_fiducials(demos, [late], radius=0.2) == {}
    pair_rip = pair([6, 4])
    assert culling.moved_fiducials(demos, [pair_rip], radius=0.1) == {"cup": ([0], pytest.approx(0.2))}


# --- cull_rips -------------------------------------------------------------------------------------------


def test_differing_demonstration_counts_are_refused() -> None:
    with pytest.raises(DataError, match=r"^cull_rips - every RIP must span the same demonstrations - got "
                                        r"differing counts\.$"):
        culling.cull_rips([rip([1, 2]), rip([1, 2, 3], durations=[1000.0] * 3)])


def test_no_candidates_keep_nothing() -> None:
    result = culling.cull_rips([])
    assert result.kept == () and result.verdicts == ()


def test_the_reason_names_a_pair_and_an_object_frame_template() -> None:
    base = pair([100, 500], spread=1e-4)
    twin = rip([105, 505], kind=rips.PAIR, fiducials=("ink", "paper"), spread=2e-4)
    assert [v.reason for v in culling.cull_rips([twin, base]).verdicts] == [
        "duplicate of candidate #1 (same moment via fiducials cup, paper)", "kept"]
    own = rip([100, 500], frame=OBJECT, spread=1e-4)
    world = rip([101, 501], fiducials=("paper",), spread=2e-4)
    assert [v.reason for v in culling.cull_rips([world, own]).verdicts] == [
        "duplicate of candidate #1 (same moment via fiducial cup in its own frame)", "kept"]


def test_object_and_world_frame_ties_go_to_the_world_frame() -> None:
    own = rip([100, 500], frame=OBJECT, spread=1e-3)
    world = rip([101, 501], spread=1e-3)          # the same spread: the world frame is preferred
    result = culling.cull_rips([own, world])
    assert [v.kept for v in result.verdicts] == [False, True]
    assert result.verdicts[0].reason == "duplicate of candidate #1 (same moment via fiducial cup)"
    tighter = rip([100, 500], frame=OBJECT, spread=0.999e-3)   # lower by more than the tie
    assert [v.kept for v in culling.cull_rips([tighter, world]).verdicts] == [True, False]


def test_preference_is_displacement_then_spread_then_time_variance_then_order() -> None:
    # one moment found by four templates: the displacement wins over a tighter pair
    tight_pair = pair([100, 500], spread=1e-5)
    loose_disp = rip([101, 501], fiducials=("paper",), spread=1e-2)
    assert [v.kept for v in culling.cull_rips([tight_pair, loose_disp]).verdicts] == [False, True]
    # equal spread: the lower time variance ([100, 500]'s normalised times vary less than [90, 510]'s)
    wide = rip([90, 510], fiducials=("paper",))
    narrow = rip([100, 500], fiducials=("ink",))
    assert wide.time_variance > narrow.time_variance
    assert [v.kept for v in culling.cull_rips([wide, narrow]).verdicts] == [False, True]
    # all equal: input order
    first, second = rip([100, 500], fiducials=("ink",)), rip([100, 500], fiducials=("paper",))
    assert [v.kept for v in culling.cull_rips([first, second]).verdicts] == [True, False]
    assert culling.cull_rips([first, second]).verdicts[1].reason == (
        "duplicate of candidate #0 (same moment via fiducial ink)")


def test_one_templates_rips_are_never_duplicates_of_each_other() -> None:
    a, b = rip([100, 500]), rip([101, 499])  # the same template, the same moment, crossing: step 2 decides
    assert culling.same_moment(a, b) and b.time_variance < a.time_variance
    assert [v.reason for v in culling.cull_rips([a, b]).verdicts] == ["contradicts order of candidate #1", "kept"]


def test_order_is_accepted_by_ascending_time_variance_and_kept_in_time_order() -> None:
    durations = [1000.0, 500.0]
    late = rip([800, 400], fiducials=("a",), durations=durations)       # normalised 0.8, 0.8: variance 0
    early = rip([300, 100], fiducials=("b",), durations=durations)      # 0.3, 0.2
    between = rip([700, 150], fiducials=("c",), durations=durations)    # 0.7, 0.3: between the two in both
    result = culling.cull_rips([late, between, early])
    assert result.kept == (early, between, late)
    assert all(v.kept for v in result.verdicts)
    crossing = rip([200, 300], fiducials=("d",), durations=durations)   # 0.2, 0.6: variance 0.04
    result = culling.cull_rips([crossing, late, early])
    assert early.time_variance < crossing.time_variance
    assert [v.reason for v in result.verdicts] == ["contradicts order of candidate #2", "kept", "kept"]
    assert result.kept == (early, late)


def test_the_transit_quorum_drops_chance_alignments_before_they_absorb_a_duplicate() -> None:
    fast = rip([100, 500], fiducials=("ink",), spread=1e-5, speeds=[3.0, 3.0])
    slow = pair([101, 501], speeds=[3.0, 3.0])
    kept_by_default = culling.cull_rips([fast, slow])
    assert [v.kept for v in kept_by_default.verdicts] == [True, False]
    result = culling.cull_rips([fast, slow], transit_quorum=3)
    assert result.verdicts[0].reason == ("passed in transit (3.0x the median speed) by only 2 demonstrations: "
                                         "likely a chance alignment (3 or more keep it)")
    assert not result.verdicts[0].kept
    # the pair is passed in transit by 2 demonstrations too: dropped as well, so nothing absorbs anything
    assert result.verdicts[1].reason.startswith("passed in transit")
    assert result.kept == ()
    assert [v.kept for v in culling.cull_rips([fast, slow], transit_quorum=2).verdicts] == [True, False]


def test_the_window_and_radius_reach_same_moment() -> None:
    a, b = rip([100, 500], fiducials=("ink",)), pair([130, 530])
    assert [v.reason for v in culling.cull_rips([a, b]).verdicts] == ["kept", "kept"]  # 0.03 apart, in order
    assert culling.cull_rips([a, b], window=0.03).verdicts[1].reason == (
        "duplicate of candidate #0 (same moment via fiducial ink)")
    span = [[0.10, 0.50], [0.10, 0.50]]
    descent = rip([150, 150], spans=span, positions=[[0, 0, 0]] * 2, speeds=[2.0, 2.0], fiducials=("ink",))
    insertion = pair([400, 400], positions=[[0, 0, 0.1]] * 2, speeds=[0.1, 0.1])
    assert culling.cull_rips([descent, insertion]).verdicts[1].reason.startswith("duplicate")
    assert [v.kept for v in culling.cull_rips([descent, insertion], radius=0.05).verdicts] == [True, True]


def test_one_demonstration_culls_by_its_own_order() -> None:
    late, early = rip([700], fiducials=("ink",)), rip([200], fiducials=("paper",))
    result = culling.cull_rips([late, early])
    assert result.kept == (early, late)


def test_close_times_are_one_moment_even_where_both_stop_apart() -> None:
    # the time rule stands alone: a stop 0.1 m away does not part two RIPs passed within the window
    a = rip([500, 500], positions=[[0, 0, 0]] * 2, speeds=[0.1, 0.1])
    b = pair([250, 250], positions=[[0, 0, 0.1]] * 2, speeds=[0.1, 0.1])
    assert culling.same_moment(a, b, window=0.25, radius=0.05)          # 0.25 apart: on the window
    assert not culling.same_moment(a, b, window=0.2499, radius=0.05)
    assert not culling.same_moment(a, b, window=0.2499)                  # radius inf: the own spans agree


def test_moved_fiducials_refuses_rips_of_other_demonstrations() -> None:
    demos = [demo_with_cup([(0, [0, 0, 0])])] * 3
    with pytest.raises(ValueError, match="zip"):
        culling.moved_fiducials(demos, [rip([2, 2])], radius=0.01)
