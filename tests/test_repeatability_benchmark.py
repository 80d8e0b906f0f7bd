"""benchmarks/repeatability.py: the counting, and its errors."""

import numpy as np

from benchmarks.repeatability import _repeated, main


def test_repeated_counts_mapped_points_inside_and_close():
    pts = np.array([[10.0, 10.0], [50.0, 20.0], [79.0, 5.0]])
    shift = np.array([[1.0, 0, 5.0], [0, 1.0, 0], [0, 0, 1.0]])  # x + 5: the last one leaves
    other = pts[:2] + [5.0, 0.0] + [[0.5, 0.0], [4.0, 0.0]]  # one within 1 px, one 4 px off
    assert _repeated(pts, other, shift, (40, 80), 1.0) == (2, 1)
    assert _repeated(pts, other, shift, (40, 80), 4.0) == (2, 2)
    assert _repeated(pts, np.zeros((0, 2)), shift, (40, 80), 3.0) == (2, 0)


def test_missing_pair_folder_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["--pairs", str(tmp_path / "nope")]) == 2
    assert "no such pair folder" in capsys.readouterr().out
