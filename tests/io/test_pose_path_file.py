"""Pose paths (issue 30, goal 4): a hand-built oriented Reproduction written as CSV, JSON and MCAP; the
JSON's orientation curve evaluated by its documented convention with textbook formulas (not scipy)
matches ``Reproduction.orientation_at``; the simulated stylus reports the gimbal's reading of the
commanded orientation, and its tracking error matches the closed form of the noise."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from ripcli import reproduce as R
from ripcli.io import csv_trace
from ripcli.io.path_file import PATH_TOPIC, write_path
from ripcli.reproduce.execute import execute
from ripcli.simulate.stylus import GIMBAL_NOISE_DEG, tracking_error
from tests.support.hand_models import SCENE, arc_model

RATE = 50.0


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def rodrigues(v: np.ndarray) -> np.ndarray:
    """exp of a rotation vector as a matrix (Rodrigues' formula)."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-15:
        return np.eye(3)
    k = v / angle
    skew = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * skew + (1 - math.cos(angle)) * skew @ skew


@pytest.fixture(scope="module")
def oriented() -> tuple[R.Reproduction, object]:
    """The arc model's reproduction with a hand-made orientation at its knots: a 170 deg turn about a
    tilted axis, knots given with alternating signs (q and -q: the writer must not care)."""
    model = arc_model()
    reproduction = R.reproduce(model, SCENE)
    n = len(reproduction.times)
    axis = np.array([0.3, 0.4, -0.866])
    axis /= np.linalg.norm(axis)
    half = np.linspace(0.0, math.radians(170), n)[:, None] / 2
    knots = np.column_stack([np.sin(half) * axis, np.cos(half)]) * np.where(np.arange(n) % 2, -1.0, 1.0)[:, None]
    return dataclasses.replace(reproduction, orientations=knots), model


def test_the_csv_is_a_pose_path_that_ripcli_reads_back(oriented, tmp_path: Path) -> None:
    reproduction, model = oriented
    write_path(tmp_path / "p.csv", reproduction, model, rate=RATE)
    assert (tmp_path / "p.csv").read_text().splitlines()[0] == "t,x,y,z,qx,qy,qz,qw"
    trace = csv_trace.read_csv_trace(tmp_path / "p.csv")
    times, positions = reproduction.sample(RATE)
    np.testing.assert_array_equal(trace.positions, positions)
    q = trace.orientations
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)  # one hemisphere
    expected = reproduction.orientation_at(times)
    assert np.allclose(np.abs(np.einsum("ij,ij->i", q, expected)), 1.0, atol=1e-15)


def test_the_json_orientation_curve_evaluates_by_its_convention(oriented, tmp_path: Path) -> None:
    reproduction, model = oriented
    write_path(tmp_path / "p.json", reproduction, model, rate=RATE)
    document = json.loads((tmp_path / "p.json").read_text())
    assert document["version"] == "1.1"
    curve = document["orientation"]
    breakpoints, knots = np.array(curve["breakpoints"]), np.array(curve["knots"])
    coefficients = np.array(curve["coefficients"])
    assert coefficients.shape == (len(breakpoints) - 1, 4, 3) and knots.shape == (len(breakpoints), 4)
    t = np.array(document["samples"]["t"])
    scipy_says = reproduction.orientation_at(t)
    for time, q in zip(t, scipy_says, strict=True):
        i = int(np.clip(np.searchsorted(breakpoints, time, side="right") - 1, 0, len(breakpoints) - 2))
        u = time - breakpoints[i]
        c = coefficients[i]
        r = ((c[0] * u + c[1]) * u + c[2]) * u + c[3]
        ours = quaternion_matrix(knots[i]) @ rodrigues(r)
        np.testing.assert_allclose(ours, quaternion_matrix(q), rtol=0, atol=1e-12)
    for i in range(len(breakpoints)):  # the curve passes every knot
        np.testing.assert_allclose(quaternion_matrix(reproduction.orientation_at([breakpoints[i]])[0]),
                                   quaternion_matrix(knots[i]), atol=1e-12)
    samples = np.array(document["samples"]["orientations"])
    assert np.allclose(np.abs(np.einsum("ij,ij->i", samples, scipy_says)), 1.0, atol=1e-15)


def test_the_mcap_path_and_the_executed_run_carry_the_orientation(oriented, tmp_path: Path) -> None:
    reproduction, model = oriented
    run = execute(reproduction, rng=np.random.default_rng(3))
    write_path(tmp_path / "p.mcap", reproduction, model, rate=RATE, fiducials=SCENE, run=run)
    with open(tmp_path / "p.mcap", "rb") as stream:
        reader = make_reader(stream)
        messages = [(channel.topic, json.loads(message.data)) for _, channel, message in reader.iter_messages()]
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    (poses,) = [payload["poses"] for topic, payload in messages if topic == PATH_TOPIC]
    times, _ = reproduction.sample(RATE)
    written = np.array([[p["orientation"][k] for k in "xyzw"] for p in poses])
    assert np.allclose(np.abs(np.einsum("ij,ij->i", written, reproduction.orientation_at(times))), 1.0, atol=1e-15)
    executed = np.array([[m["pose"]["orientation"][k] for k in "xyzw"] for t, m in messages if t == "/stylus/pose"])
    np.testing.assert_array_equal(executed, run.orientations)
    error = json.loads(metadata["ripcli.reproduction"]["tracking_error"])
    # a rotation vector of per-axis std s has rms angle s sqrt(3)
    assert error["orientation_rms_deg"] == pytest.approx(GIMBAL_NOISE_DEG * math.sqrt(3), rel=0.1)
    assert error["orientation_source"] == "commanded path (passive gimbal)"


def test_orientation_leaves_the_executed_positions_alone(oriented) -> None:
    reproduction, _ = oriented
    plain = dataclasses.replace(reproduction, orientations=None)
    with_q = execute(reproduction, rng=np.random.default_rng(8))
    without = execute(plain, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(with_q.positions, without.positions)
    assert without.orientations is None and tracking_error(without).orientation_rms is None
    assert tracking_error(with_q).orientation_max < 1.0
