"""examples/slam_backend.py: FrameResult fed into a back-end of its own, as a COLMAP model."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

from geometry.so3 import quat_to_matrix

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def backend():
    return runpy.run_path(str(ROOT / "examples" / "slam_backend.py"), run_name="slam_backend")


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    from synthetic import SyntheticConfig, render_sequence

    cfg = SyntheticConfig(frames=30, width=240, height=180, profile="forward", seed=3)
    return render_sequence(tmp_path_factory.mktemp("backend") / "seq", cfg)


def _read_model(folder: Path):
    rows = lambda name: [  # noqa: E731
        line.split()
        for line in (folder / name).read_text().splitlines()
        if not line.startswith("#")
    ]
    fx, fy, cx, cy = map(float, rows("cameras.txt")[0][4:8])
    lines = rows("images.txt")
    images = {}
    for head, obs in zip(lines[0::2], lines[1::2], strict=True):
        qw, qx, qy, qz, tx, ty, tz = map(float, head[1:8])
        R = quat_to_matrix(np.array([qx, qy, qz, qw]))
        uv = np.array(obs, float).reshape(-1, 3)
        images[int(head[0])] = (R, np.array([tx, ty, tz]), uv)
    points = {
        int(r[0]): (np.array(r[1:4], float), np.array(r[8:], int).reshape(-1, 2))
        for r in rows("points3D.txt")
    }
    return (fx, fy, cx, cy), images, points


def test_the_model_reprojects_onto_its_observations(backend, sequence, tmp_path, capsys):
    out = tmp_path / "colmap"
    assert backend["main"]([str(sequence), "--tracker", "klt", "--out", str(out)]) == 0
    assert "COLMAP model in" in capsys.readouterr().out
    (fx, fy, cx, cy), images, points = _read_model(out)
    assert len(images) >= 3 and len(points) >= 50
    errors = []
    for point_id, (xyz, track) in points.items():
        assert len(track) >= 2
        for image_id, index in track:
            R, t, uv = images[image_id]
            assert int(uv[index, 2]) == point_id  # both files name the same observation
            p = R @ xyz + t
            assert p[2] > 0  # in front of the camera
            projected = np.array([fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy])
            errors.append(np.linalg.norm(projected - uv[index, :2]))
    assert np.median(errors) < 1.0 and np.percentile(errors, 90) < 3.0


def test_pycolmap_reads_the_model(backend, sequence, tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    out = tmp_path / "colmap"
    assert backend["main"]([str(sequence), "--tracker", "klt", "--out", str(out)]) == 0
    model = pycolmap.Reconstruction()
    model.read_text(str(out))
    _, images, points = _read_model(out)
    assert model.num_images() == len(images) and model.num_points3D() == len(points)
