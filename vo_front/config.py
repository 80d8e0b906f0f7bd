"""One typed configuration tree for a run: ``VOConfig``.

    from vo_front.config import VOConfig

    config = VOConfig.load("my_run.yaml").override(["tracker.name=klt"])
    config.save("resolved.yaml")

A YAML file holds only the settings it changes; every other field keeps its default. The
defaults live in the component dataclasses (one place each), and the evidence behind them
in ``docs/design_decisions.md``.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from geometry.smoother import SmootherConfig
from tracker.klt import KLTConfig
from tracker.learned import LearnedConfig
from vo_front.errors import VoFrontError
from vo_front.odometry_base import OdometryConfig
from vo_front.redetect import RedetectConfig

__all__ = ["ConfigError", "FrontendConfig", "TrackerConfig", "VOConfig"]


class ConfigError(VoFrontError, ValueError):
    """A config file or ``--set`` override names an unknown key or holds a bad value."""


@dataclass
class FrontendConfig:
    """How tracks are kept alive: anchors, re-detection, and KLT's help at the image edge."""

    max_history: int = 32  # positions kept per track (for tails / velocity)
    # move tracks from an anchor frame straight into the current one, so per-step errors do
    # not accumulate; None = anchored for every tracker but KLT (KLT is better chained)
    anchored: bool | None = None
    anchor_max_age: int = 20  # frames until a new anchor, where new tracks are detected
    anchor_min_share: float = 0.8  # a new anchor sooner when fewer of its tracks are left
    min_texture: float = 2.0  # grey-level std below which a frame counts as textureless
    # trackers weak near the image edge (Tracker.border_fallback: the learned one): tracks
    # within this many px of it are moved by KLT from the previous frame; None = never
    border_band: float | None = 12.0
    # anchored, with the border fallback: between anchors, new tracks start within this many
    # px of the edge where the flow brings content into view, moved by KLT until the next
    # anchor; None = new tracks on anchor frames only
    entry_band: float | None = 32.0
    entry_max_flow: float = 16.0  # px per frame: no entry births in faster flow
    redetect: RedetectConfig = field(default_factory=RedetectConfig)  # where tracks start


@dataclass
class TrackerConfig:
    """Which keypoint tracker runs, and the settings of each."""

    name: str = "transformer"  # "transformer" (the learned tracker) | "klt" (the baseline)
    transformer: LearnedConfig = field(default_factory=LearnedConfig)  # the learned tracker
    klt: KLTConfig = field(default_factory=KLTConfig)  # OpenCV pyramidal Lucas-Kanade

    def __post_init__(self) -> None:
        if self.name not in ("transformer", "klt"):
            raise ValueError(f"tracker.name must be 'transformer' or 'klt', got {self.name!r}")

    @property
    def selected(self) -> LearnedConfig | KLTConfig:
        """The settings of the tracker ``name`` picks."""
        return getattr(self, self.name)


@dataclass
class VOConfig:
    """Every setting of a run, one section per component."""

    frontend: FrontendConfig = field(default_factory=FrontendConfig)  # tracks and anchors
    tracker: TrackerConfig = field(default_factory=TrackerConfig)  # the keypoint tracker
    odometry: OdometryConfig = field(default_factory=OdometryConfig)  # poses and the map
    smoother: SmootherConfig = field(default_factory=SmootherConfig)  # the keyframe window

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every setting (YAML / JSON ready: tuples become lists)."""
        return _plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None, source: str = "config") -> VOConfig:
        """Defaults, with the settings ``data`` names replaced (ConfigError names ``source``
        and the key on an unknown key or a value of the wrong type)."""
        return _build(cls, data or {}, source, "")

    @classmethod
    def load(cls, path: str | Path) -> VOConfig:
        """Defaults, with the settings of the YAML file ``path`` replaced."""
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except OSError as exc:
            raise ConfigError(f"config {path}: cannot read it ({exc.strerror or exc})") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"config {path}: not valid YAML ({exc})") from None
        if data is not None and not isinstance(data, dict):
            raise ConfigError(f"config {path}: expected a mapping of sections, got {data!r}")
        return cls.from_dict(data, str(path))

    def save(self, path: str | Path) -> None:
        """Write every setting to the YAML file ``path``."""
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    def override(self, assignments: Iterable[str]) -> VOConfig:
        """A copy with ``section.key=value`` assignments applied (values in YAML syntax:
        ``null``, ``true``, ``12``, ``klt``)."""
        data = self.to_dict()
        for text in assignments:
            key, sep, value = text.partition("=")
            if not sep or not key.strip():
                raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. tracker.name=klt")
            *parents, leaf = key.strip().split(".")
            node = data
            for i, part in enumerate(parents):
                node = node.get(part) if isinstance(node, dict) else None
                if not isinstance(node, dict):
                    where = ".".join(parents[: i + 1])
                    raise ConfigError(f"--set {text!r}: {where} is not a config section")
            if leaf not in node:
                raise ConfigError(f"--set {text!r}: unknown key {key.strip()!r}")
            try:
                node[leaf] = yaml.safe_load(value)
            except yaml.YAMLError as exc:
                raise ConfigError(f"--set {text!r}: not a YAML value ({exc})") from None
        return type(self).from_dict(data, "--set")


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _build(cls: type, data: Any, source: str, prefix: str) -> Any:
    """Instance of the dataclass ``cls`` from ``data``, every value checked against its type."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: {prefix.rstrip('.') or 'config'} must be a mapping")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(
            f"{source}: unknown key {prefix}{unknown[0]}; known keys of "
            f"{prefix.rstrip('.') or 'the config'}: {', '.join(sorted(names))}"
        )
    kwargs = {k: _value(hints[k], v, source, f"{prefix}{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: {prefix.rstrip('.') or 'config'}: {exc}") from None


def _value(hint: Any, value: Any, source: str, key: str) -> Any:
    """``value`` as the type ``hint`` of the field ``key`` (ConfigError if it is not one)."""
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, source, f"{key}.")
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for arg in (a for a in args if a is not type(None)):
            try:
                return _value(arg, value, source, key)
            except ConfigError:
                pass
    elif origin is tuple and isinstance(value, list | tuple):
        items = args if len(args) != 2 or args[1] is not Ellipsis else (args[0],) * len(value)
        if len(items) == len(value):
            return tuple(_value(a, v, source, key) for a, v in zip(items, value, strict=True))
    elif origin is dict and isinstance(value, dict):
        return dict(value)
    elif hint is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    elif hint is Any or (isinstance(hint, type) and type(value) is hint):
        return value
    raise ConfigError(f"{source}: {key} = {value!r} is not of type {_type_name(hint)}")


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")
