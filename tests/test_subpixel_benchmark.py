"""experiments/subpixel.py: the learned tracker's sub-pixel error by anchor gap and polish."""

from __future__ import annotations

import json

from experiments import subpixel


def test_polish_lowers_the_error_on_a_rendered_sequence(tmp_path, capsys):
    from synthetic import SyntheticConfig, render_sequence

    seq = render_sequence(
        tmp_path / "seq", SyntheticConfig(frames=8, width=240, height=180, profile="handheld")
    )
    out = tmp_path / "subpixel.json"
    assert subpixel.main([str(seq), "--anchors", "0", "--gaps", "1,6", "--json", str(out)]) == 0
    assert capsys.readouterr().out.count("\n| ") == 2  # one row per gap
    rows = json.loads(out.read_text())["rows"]
    assert {(r["gap"], r["polish"]) for r in rows} == {
        (g, p) for g in (1, 6) for p in subpixel.POLISHES
    }
    for gap in (1, 6):
        median = {r["polish"]: r["median_px"] for r in rows if r["gap"] == gap}
        assert all(r["points"] > 50 for r in rows if r["gap"] == gap)
        # the model's own positions are good to ~a pixel; each polish brings them well below
        assert median["translation"] < 0.6 * median["none"]
        assert median["affine"] < 0.6 * median["none"]


def test_a_folder_without_depth_is_a_clear_error(tmp_path, capsys):
    try:
        subpixel.main([str(tmp_path)])
    except SystemExit as exc:
        assert exc.code == 2
    assert "not a rendered sequence" in capsys.readouterr().err
