"""The benchmark harness: limits enforced, memory measured from outside, the weight transfer to the peer."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from benchmarks import measure, peers, report

PY = sys.executable


def test_run_limited_measures_wall_time_and_success():
    m = measure.run_limited([PY, "-c", "import time; time.sleep(0.5)"], timeout_s=10, memory_limit_mb=4096)
    assert m.status == measure.OK and m.returncode == 0
    assert 0.5 <= m.wall_s < 5.0


def test_run_limited_kills_on_timeout():
    m = measure.run_limited([PY, "-c", "import time; time.sleep(30)"], timeout_s=0.5, memory_limit_mb=4096)
    assert m.status == measure.TIMEOUT
    assert 0.5 <= m.wall_s < 5.0


def test_run_limited_peak_memory_counts_children_and_kills_above_limit():
    # a child process holds 300 MiB: the parent's own footprint is small, so only the tree sum exceeds 200 MiB
    hold = "import time; b = bytearray(300 * 2**20); b[::4096] = b'x' * len(b[::4096]); time.sleep(3)"
    code = f"import subprocess, sys; subprocess.run([sys.executable, '-c', {hold!r}])"
    m = measure.run_limited([PY, "-c", code], timeout_s=20, memory_limit_mb=200)
    assert m.status == measure.OUT_OF_MEMORY
    assert m.peak_rss_mb > 200
    ok = measure.run_limited([PY, "-c", code], timeout_s=20, memory_limit_mb=4096)
    assert ok.status == measure.OK
    assert 300 <= ok.peak_rss_mb < 600


def test_run_limited_reports_errors_and_crashes():
    m = measure.run_limited([PY, "-c", "import sys; sys.exit('bad input — fix it')"], timeout_s=10,
                            memory_limit_mb=4096)
    assert m.status == measure.ERROR and m.returncode == 1 and m.message == "bad input — fix it"
    m = measure.run_limited([PY, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)"], timeout_s=10,
                            memory_limit_mb=4096)
    assert m.status == measure.CRASH and m.message.startswith("SIGSEGV")


def test_max_weight_gradient_of_a_linear_field():
    rng = np.random.default_rng(1)
    vertices = rng.uniform(-10, 10, size=(30, 3))
    faces = np.array([[i, i + 1, i + 2] for i in range(0, 27, 3)])
    slope = np.array([0.3, -0.2, 0.1])
    weights = vertices @ slope
    expected = 0.0
    for tri in faces:
        normal = np.cross(vertices[tri[1]] - vertices[tri[0]], vertices[tri[2]] - vertices[tri[0]])
        normal /= np.linalg.norm(normal)
        expected = max(expected, np.linalg.norm(slope - normal * (slope @ normal)))  # in-plane part
    assert peers.max_weight_gradient(vertices, faces, weights) == pytest.approx(expected, rel=1e-9)
    assert peers.max_weight_gradient(vertices, faces, np.full(30, 2.0)) == pytest.approx(0.0, abs=1e-12)


def test_vertex_radii_take_the_nearest_sample(tmp_path):
    samples = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]])
    np.savez(tmp_path / "f.npz", samples=samples, radius=np.array([6.0, 8.0, 10.0]))
    vertices = np.array([[1.0, 1, 0], [9, 1, 0], [1, 8, 0], [6, 0, 0]])
    assert peers.vertex_radii(vertices, str(tmp_path / "f.npz")).tolist() == [6.0, 8.0, 10.0, 8.0]


def test_growth_ratios_and_marks():
    def run(res, scale):
        return {"part": "p", "resolution": res, "tool": "ours", "status": "ok", "wall_s": 2.0 * scale,
                "stages": {"signed_distance": 1.0 * scale, "shape_diameter": 1.0 * scale ** 0.9}}
    grown = report.growth({"runs": [run(256, 1.0), run(512, 10.0)]})["p"]
    assert grown["signed_distance"] == pytest.approx(10.0)
    assert grown["shape_diameter"] == pytest.approx(10.0 ** 0.9)
    assert report._growth_cell("signed_distance", grown["signed_distance"]).endswith("✗")
    assert report._growth_cell("signed_distance", 8.5).endswith("✓")
    assert report._growth_cell("shape_diameter", 5.5).endswith("✗")
