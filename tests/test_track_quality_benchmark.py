"""experiments/track_quality.py: the front-end's tracks scored against rendered truth."""

from __future__ import annotations

import json

import pytest

from experiments import track_quality
from vo_front.tracks import EndReason


def test_tracks_are_scored_against_the_rendered_truth(tmp_path, capsys):
    from synthetic import SyntheticConfig, render_sequence

    seq = render_sequence(
        tmp_path / "seq", SyntheticConfig(frames=10, width=240, height=180, profile="handheld")
    )
    out = tmp_path / "quality.json"
    args = [str(seq), "--trackers", "klt,transformer", "--frames", "10", "--every", "2"]
    args += ["--set", "frontend.max_history=32"]  # the default: --set reaches the runs
    assert track_quality.main([*args, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.count("why tracks end") == 2 and printed.count("distance to the image edge") == 2
    doc = json.loads(out.read_text())
    assert doc["set"] == ["frontend.max_history=32"]
    for name in ("klt", "transformer"):
        summary = doc[name]
        assert set(summary["ends"]) <= set(EndReason.ALL)
        bins = summary["live_by_edge_distance"]
        assert [b["edge_px"][0] for b in bins] == [lo for lo, _ in track_quality.EDGE_BINS]
        interior = bins[-1]
        # slow handheld motion over 10 frames: both trackers are well within a pixel inside
        assert interior["points"] > 500 and interior["median_px"] < 0.5
        assert interior["share_over_2px"] < 0.05


def test_a_folder_without_depth_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        track_quality.main([str(tmp_path)])
    assert exc.value.code == 2
    assert "not a rendered sequence" in capsys.readouterr().err
