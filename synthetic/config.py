"""`SyntheticConfig`: every knob of a rendered sequence, with defaults that work."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path

from synthetic.errors import SyntheticConfigError

__all__ = ["PROFILES", "SyntheticConfig"]

# name -> (speed m/s, rotation rate deg/s (RMS), exposure variation (log-gain amplitude), help)
PROFILES: dict[str, tuple[float, float, float, str]] = {
    "handheld": (0.3, 20.0, 0.0, "slow hand-held walk along the room, looking around"),
    "fast": (0.6, 90.0, 0.0, "fast pans (large yaw sweeps) while walking"),
    "forward": (1.0, 4.0, 0.0, "forward motion along a loop, looking where it goes"),
    "rotation": (0.0, 30.0, 0.0, "pure rotation: camera centre fixed, looking around"),
    "stationary": (0.3, 20.0, 0.0, "hand-held with stationary spells (exactly still poses)"),
    "illumination": (0.3, 20.0, 0.6, "hand-held plus strong global exposure changes"),
    "occlusion": (0.4, 15.0, 0.0, "orbit close around the central box: many occlusions"),
}


@dataclass
class SyntheticConfig:
    """One rendered sequence: scene, trajectory, camera and photometric settings.

    ``speed``, ``rotation_rate`` and ``exposure_variation`` default (``None``) to
    the profile's values in ``PROFILES``.
    """

    frames: int = 300
    profile: str = "handheld"
    seed: int = 0
    width: int = 640
    height: int = 480
    fps: float = 30.0
    speed: float | None = None  # m/s along the path
    rotation_rate: float | None = None  # RMS angular rate of the look-around, deg/s
    textures: str | Path | list[str | Path] | None = None  # photo folder(s); None = procedural
    focal: float | None = None  # pixels; None = 525 * width / 640 (TUM-like field of view)
    noise_sigma: float = 1.0  # Gaussian sensor noise, grey levels (0..255)
    exposure_variation: float | None = None  # amplitude of log exposure gain
    motion_blur: int = 0  # sub-frame renders averaged per frame; 0 or 1 = off
    shutter: float = 0.5  # exposure time as a fraction of the frame period (motion blur)
    antialias: int = 1  # supersampling factor for the image (1 = off; s costs about s^2)
    num_boxes: int = 5  # boxes standing along the walls (plus one in the centre)
    texel_size: float = 0.005  # metres per texture pixel
    write_depth: bool = True  # depth/<ts>.png (uint16, metres * 5000) + depth.txt
    start_time: float = 0.0  # timestamp of frame 0, seconds

    def validate(self) -> SyntheticConfig:
        """Raise SyntheticConfigError naming the first bad setting; return self."""

        def bad(name: str, value: object, want: str) -> SyntheticConfigError:
            return SyntheticConfigError(f"SyntheticConfig.{name}={value!r} is invalid: {want}")

        if self.profile not in PROFILES:
            raise bad("profile", self.profile, f"use one of {sorted(PROFILES)}")
        for name in ("frames", "width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1:
                raise bad(name, v, "must be a positive integer")
        if self.width < 16 or self.height < 16:
            raise bad("width/height", (self.width, self.height), "use at least 16x16 pixels")
        for name in ("fps", "texel_size"):
            v = getattr(self, name)
            if not (isinstance(v, numbers.Real) and math.isfinite(v) and v > 0):
                raise bad(name, v, "must be a positive number")
        for name in ("speed", "rotation_rate", "exposure_variation", "focal"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, numbers.Real) and math.isfinite(v) and v >= 0):
                raise bad(name, v, "must be a non-negative number or None (profile default)")
        if self.focal is not None and self.focal <= 0:
            raise bad("focal", self.focal, "must be positive")
        if not (0 <= self.noise_sigma < 64):
            raise bad("noise_sigma", self.noise_sigma, "use 0 (off) to ~10 grey levels")
        if isinstance(self.motion_blur, bool) or not isinstance(self.motion_blur, numbers.Integral):
            raise bad("motion_blur", self.motion_blur, "number of sub-frames, an integer")
        if not (0 <= self.motion_blur <= 32):
            raise bad("motion_blur", self.motion_blur, "use 0 (off) to 32 sub-frames")
        aa = self.antialias
        if isinstance(aa, bool) or not isinstance(aa, numbers.Integral) or not 1 <= aa <= 4:
            raise bad("antialias", aa, "supersampling factor, an integer 1 (off) to 4")
        if not (0 < self.shutter <= 1):
            raise bad("shutter", self.shutter, "fraction of the frame period in (0, 1]")
        if not (0 <= self.num_boxes <= 12):
            raise bad("num_boxes", self.num_boxes, "use 0 to 12")
        if self.texel_size < 0.001:
            raise bad("texel_size", self.texel_size, "use >= 0.001 m (textures get too big)")
        return self

    @property
    def resolved_speed(self) -> float:
        return PROFILES[self.profile][0] if self.speed is None else float(self.speed)

    @property
    def resolved_rotation_rate(self) -> float:
        rate = self.rotation_rate
        return PROFILES[self.profile][1] if rate is None else float(rate)

    @property
    def resolved_exposure_variation(self) -> float:
        v = self.exposure_variation
        return PROFILES[self.profile][2] if v is None else float(v)

    @property
    def resolved_focal(self) -> float:
        return 525.0 * self.width / 640.0 if self.focal is None else float(self.focal)
