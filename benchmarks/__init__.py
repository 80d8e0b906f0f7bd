"""The product benchmarks: ``tracking`` (tracker accuracy), ``vo`` (trajectory error) and
``speed`` (per-frame latency). Run one as ``python -m benchmarks.vo`` or
``python benchmarks/vo.py``; results go under ``out/``."""
