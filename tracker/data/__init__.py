"""Training pairs for the tracker, generated on the fly (see docs/ARCHITECTURE.md).

>>> ds = make_pair_dataset("homography", "train", PairConfig(), seed=0)
"""

from tracker.data.config import PairConfig, PrimitivesConfig
from tracker.data.dataset import PairDataset
from tracker.data.homography import LEVELS, HomographyLevel, Photometric
from tracker.data.pairs import KINDS, make_pair_dataset
from tracker.data.photos import DataError

__all__ = [
    "KINDS",
    "LEVELS",
    "DataError",
    "HomographyLevel",
    "PairConfig",
    "PairDataset",
    "Photometric",
    "PrimitivesConfig",
    "make_pair_dataset",
]
