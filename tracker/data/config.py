"""The configuration of the training pair generators."""

from __future__ import annotations

from dataclasses import dataclass, field

from tracker.data.homography import TRAINING_JITTER, Photometric, get_level
from tracker.data.photos import DataError


@dataclass
class PrimitivesConfig:
    """The paper's synthetic pairs: primitives on a background, a big cube in front."""

    background_shift: float = 16.0  # mean background displacement, px
    cube_shift: float = 50.0  # mean cube displacement, px
    shift_jitter: float = 0.25  # displacements drawn in mean * (1 +- shift_jitter)
    background_level: str = "easy"  # small homography added to the background shift ...
    background_homography_scale: float = 0.3  # ... with the level's ranges scaled by this
    cube_size: tuple[float, float] = (0.35, 0.55)  # cube edge on screen, fraction of min(H, W)
    num_shapes: tuple[int, int] = (25, 45)  # primitives drawn on the background
    noise_std: float = 0.02  # image noise (fraction of full range)


@dataclass
class PairConfig:
    """How pairs are generated; the same config drives every ``kind``."""

    height: int = 256  # crop size; multiples of 32
    width: int = 256
    num_points: int = 256  # queries per pair (fixed, so batches stack)
    levels: tuple[str, ...] = ("easy", "hard", "illumination")  # homography levels, uniform mix
    random_fraction: float = 0.25  # share of queries at uniform random positions
    include_occluded: bool = True  # False: only visible queries (curriculum stage 1)
    occluder_probability: float = 0.7  # chance of pasting a patch of another photo on image 2
    occluder_area: tuple[float, float] = (0.05, 0.25)  # its area, fraction of the image
    margin: float = 4.0  # px: points this close to a border / occlusion edge are left out
    max_gap: int = 20  # rendered pairs: frames apart (30 Hz), drawn from 1..max_gap
    photo_scale: tuple[float, float] = (0.6, 1.6)  # photo resize range (log-uniform, then cover)
    jitter: Photometric = field(default_factory=lambda: TRAINING_JITTER)  # on both images
    num_samples: int | None = None  # pairs per pass; None = endless stream
    data_root: str | None = None  # folder holding photos/; None = $VO_FRONT_DATA or ../shared/data
    primitives: PrimitivesConfig = field(default_factory=PrimitivesConfig)

    def validate(self) -> None:
        """Raise :class:`DataError` naming the bad field."""
        for name in ("height", "width"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 64 or v % 32:
                raise DataError(f"PairConfig.{name}={v!r}: must be an int >= 64, multiple of 32.")
        if not isinstance(self.num_points, int) or self.num_points < 1:
            raise DataError(f"PairConfig.num_points={self.num_points!r}: must be an int >= 1.")
        if not self.levels:
            raise DataError("PairConfig.levels is empty; name at least one level, e.g. ('hard',).")
        for lv in self.levels:
            get_level(lv)
        for name in ("random_fraction", "occluder_probability"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise DataError(f"PairConfig.{name}={v!r}: must lie in [0, 1].")
        lo, hi = self.occluder_area
        if not 0.0 < lo <= hi < 1.0:
            raise DataError(
                f"PairConfig.occluder_area={self.occluder_area!r}: need 0 < lo <= hi < 1."
            )
        lo, hi = self.photo_scale
        if not 0.0 < lo <= hi:
            raise DataError(f"PairConfig.photo_scale={self.photo_scale!r}: need 0 < lo <= hi.")
        if not isinstance(self.max_gap, int) or self.max_gap < 1:
            raise DataError(f"PairConfig.max_gap={self.max_gap!r}: must be an int >= 1 frame.")
        if self.num_samples is not None and self.num_samples < 1:
            raise DataError(f"PairConfig.num_samples={self.num_samples!r}: use None or >= 1.")
