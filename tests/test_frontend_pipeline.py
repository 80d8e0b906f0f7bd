"""Frontend.prefetch: the next frame's tracker.prepare in a worker thread, same results."""

from __future__ import annotations

import numpy as np
import pytest

from vo_front.config import VOConfig
from vo_front.frontend import Frontend


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    from synthetic import SyntheticConfig, render_sequence
    from vo_front.sequences import open_sequence

    out = tmp_path_factory.mktemp("pipeline") / "seq"
    cfg = SyntheticConfig(frames=8, width=160, height=128, profile="handheld", seed=2)
    seq = open_sequence(render_sequence(out, cfg))
    return seq.camera, [(f.image, f.timestamp) for f in seq]


@pytest.fixture(scope="module")
def learned():
    from tracker.registry import create_tracker

    return create_tracker("transformer", num_threads=1)


def _run(camera, frames, tracker, mode: str):
    fe = Frontend(camera, VOConfig(), tracker=tracker)
    calls = []
    prepare = tracker.prepare

    def counted(image):
        calls.append(1)
        return prepare(image)

    tracker.prepare = counted
    out = []
    try:
        for i, (image, ts) in enumerate(frames):
            if mode == "ahead" and i + 1 < len(frames):
                fe.prefetch(frames[i + 1][0])
            if mode == "stale":
                fe.prefetch(np.zeros_like(image))  # never processed: dropped, not used
            out.append(fe.process(image, ts))
    finally:
        fe.close()
        del tracker.prepare
    return out, len(calls)


def test_prefetch_gives_the_same_results(frames, learned):
    camera, seq = frames
    plain, n_plain = _run(camera, seq, learned, "none")
    ahead, n_ahead = _run(camera, seq, learned, "ahead")
    stale, _ = _run(camera, seq, learned, "stale")
    assert n_plain == n_ahead == len(seq)  # each frame prepared once, ahead or inline
    for a, b, c in zip(plain, ahead, stale, strict=True):
        for other in (b, c):
            np.testing.assert_array_equal(a.tracks.ids, other.tracks.ids)
            np.testing.assert_array_equal(a.tracks.pixels, other.tracks.pixels)
            np.testing.assert_array_equal(a.pose, other.pose)
    assert len(plain[-1].tracks) > 0


def test_prefetch_of_a_bad_frame_is_reported_by_process(frames, learned):
    camera, seq = frames
    fe = Frontend(camera, VOConfig(), tracker=learned)
    fe.prefetch("not an image")  # nothing raised here
    fe.prefetch(np.zeros((10, 10), np.uint8))  # the wrong size: skipped by process
    result = fe.process(np.zeros((10, 10), np.uint8), 0.0)
    assert result.skipped and "differs from the camera" in result.message
    first = fe.process(seq[0][0], seq[0][1])
    assert not first.skipped and len(first.tracks) > 0
    fe.close()
    fe.close()  # twice is fine
