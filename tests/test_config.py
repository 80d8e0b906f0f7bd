"""VOConfig: one typed tree of every setting, YAML round trips, --set overrides, checks."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from geometry.smoother import SmootherConfig
from tracker.klt import KLTConfig
from tracker.learned import LearnedConfig
from tracker.refine import RefineConfig
from vo_front.config import ConfigError, FrontendConfig, TrackerConfig, VOConfig
from vo_front.odometry_base import OdometryConfig
from vo_front.redetect import RedetectConfig

SECTIONS = (
    VOConfig,
    FrontendConfig,
    RedetectConfig,
    TrackerConfig,
    LearnedConfig,
    RefineConfig,
    KLTConfig,
    OdometryConfig,
    SmootherConfig,
)


def test_defaults_round_trip_through_yaml(tmp_path):
    config = VOConfig()
    assert set(config.to_dict()) == {"frontend", "tracker", "odometry", "smoother"}
    assert VOConfig.from_dict(config.to_dict()) == config
    config.save(tmp_path / "config.yaml")
    assert VOConfig.load(tmp_path / "config.yaml") == config
    (tmp_path / "empty.yaml").write_text("")
    assert VOConfig.load(tmp_path / "empty.yaml") == config


def test_a_file_changes_only_what_it_names(tmp_path):
    path = tmp_path / "klt.yaml"
    path.write_text("tracker:\n  name: klt\n  klt:\n    win_size: 15\n")
    config = VOConfig.load(path)
    assert config.tracker.name == "klt" and config.tracker.selected.win_size == 15
    assert config.frontend == FrontendConfig() and config.odometry == OdometryConfig()


def test_overrides_are_typed_and_return_a_copy():
    base = VOConfig()
    config = base.override(
        [
            "tracker.transformer.refine.affine_window=null",
            "frontend.redetect.grid=[4, 3]",
            "frontend.anchored=false",
            "odometry.ransac_threshold_px=2",
            "smoother.backend=isam2",
        ]
    )
    assert config.tracker.transformer.refine.affine_window is None
    assert config.frontend.redetect.grid == (4, 3)
    assert config.frontend.anchored is False
    assert config.odometry.ransac_threshold_px == 2.0
    assert isinstance(config.odometry.ransac_threshold_px, float)
    assert config.smoother.backend == "isam2"
    assert base == VOConfig()  # untouched


@pytest.mark.parametrize(
    "assignment, message",
    [
        ("frontend.anchor_age=3", "unknown key 'frontend.anchor_age'"),
        ("frontend.anchor_max_age.x=3", "frontend.anchor_max_age is not a config section"),
        ("frontend.anchor_max_age=2.5", "is not of type int"),
        ("frontend.anchored=1", "frontend.anchored"),
        ("odometry.min_tracks=true", "is not of type int"),
        ("frontend.redetect.grid=[1, 2, 3]", "frontend.redetect.grid"),
        ("tracker.name=sift", "tracker.name must be"),
        ("frontend.redetect.target_tracks=0", "target_tracks must be >= 1"),
        ("frontend", "expected KEY=VALUE"),
        ("frontend.border_band=[", "not a YAML value"),
    ],
)
def test_bad_overrides_name_the_key(assignment, message):
    with pytest.raises(ConfigError, match="--set") as info:
        VOConfig().override([assignment])
    assert message in str(info.value)


def test_a_section_that_is_not_a_mapping_is_an_error():
    with pytest.raises(ConfigError, match="run.yaml: frontend must be a mapping"):
        VOConfig.from_dict({"frontend": 3}, "run.yaml")


@pytest.mark.parametrize("cls", SECTIONS, ids=lambda c: c.__name__)
def test_every_setting_says_what_it_does(cls):
    """Each field has a comment: on its own line, or on the line(s) just above it."""
    lines = inspect.getsource(cls).splitlines()
    for f in dataclasses.fields(cls):
        row = next(i for i, line in enumerate(lines) if line.strip().startswith(f"{f.name}:"))
        inline = "  # " in lines[row]
        above = lines[row - 1].strip().startswith("#")
        assert inline or above, f"{cls.__name__}.{f.name} has no comment"
