"""Analysis scripts behind the design decisions (experiments/README.md); not the product.
Run one as ``python -m experiments.noise_floor`` or ``python experiments/noise_floor.py``."""
