"""Tests of the tracker's training pairs (tracker.data)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from tracker.data import DataError, PairConfig, make_pair_dataset
from tracker.data.homography import (
    LEVELS,
    apply_homography,
    homography_pair,
    sample_homography,
)
from tracker.data.photos import SPLITS, split_photos

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def smooth_photo(width: int = 400, height: int = 300, seed: int = 0) -> np.ndarray:
    """A smooth random grey image (bilinear sampling of it is nearly exact)."""
    rng = np.random.default_rng(seed)
    small = rng.uniform(0, 255, (height // 20 + 2, width // 20 + 2)).astype(np.float32)
    image = cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    image = cv2.GaussianBlur(image, (0, 0), 4.0)
    return np.clip(image, 0, 255).astype(np.uint8)


def textured_photo(width: int = 400, height: int = 300, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    image = smooth_photo(width, height, seed)
    for _ in range(60):
        p = rng.integers([0, 0], [width, height], size=(3, 2)).astype(np.int32)
        cv2.fillConvexPoly(image, p, int(rng.integers(0, 256)))
    return image


@pytest.fixture()
def photo_root(tmp_path: Path) -> Path:
    """A tiny data folder laid out like ../shared/data/photos."""
    for k, (name, count) in enumerate([("coco_train", 3), ("bsds_train", 3), ("bsds_val", 2)]):
        folder = tmp_path / "photos" / name
        folder.mkdir(parents=True)
        for i in range(count):
            cv2.imwrite(str(folder / f"{name}_{i}.png"), textured_photo(seed=10 * k + i))
    return tmp_path


def test_homography_geometry_is_exact() -> None:
    rng = np.random.default_rng(1)
    photo = smooth_photo()
    pair = homography_pair(rng, photo, 256, 192, "hard", margin=4.0)
    pts = rng.uniform([20, 20], [236, 172], size=(400, 2)).astype(np.float32)
    p2, visible, ambiguous = pair.label(pts)
    ok = visible & ~ambiguous
    assert ok.sum() > 50
    i1 = pair.image1.astype(np.float32)
    i2 = pair.image2.astype(np.float32)
    v1 = cv2.remap(i1, pts[ok, 0].reshape(-1, 1), pts[ok, 1].reshape(-1, 1), cv2.INTER_LINEAR)
    v2 = cv2.remap(i2, p2[ok, 0].reshape(-1, 1), p2[ok, 1].reshape(-1, 1), cv2.INTER_LINEAR)
    assert np.median(np.abs(v1 - v2)) < 1.5
    # the homography maps the four image corners consistently
    corners = np.array([[0, 0], [255, 0], [0, 191]], np.float32)
    mapped, front = apply_homography(pair.H, corners)
    hom = np.c_[corners, np.ones(3)] @ pair.H.T
    assert front.all() and np.allclose(mapped, hom[:, :2] / hom[:, 2:], atol=1e-3)


def test_visible_flags_at_borders() -> None:
    rng = np.random.default_rng(0)
    shift = np.array([[1, 0, 30.0], [0, 1, -20.0], [0, 0, 1]])  # x + 30, y - 20
    pair = homography_pair(rng, smooth_photo(), 128, 128, "easy", H=shift, margin=3.0)
    pts = np.array(
        [[10, 60], [96, 60], [98, 60], [100, 60], [60, 18], [60, 22], [60, 30]], np.float32
    )
    p2, visible, ambiguous = pair.label(pts)
    np.testing.assert_allclose(p2, pts + [30, -20], atol=1e-4)
    # x2 = 40, 126 inside, 128 and 130 outside (W - 1 = 127); y2 = -2 outside, 2 and 10 inside
    assert visible.tolist() == [True, True, False, False, False, True, True]
    assert ambiguous.tolist() == [False, True, True, False, True, True, False]


def test_levels_grow_in_difficulty() -> None:
    rng = np.random.default_rng(0)
    corners = np.array([[0, 0], [639, 0], [639, 479], [0, 479]], np.float32)
    motion = {}
    for name in ("easy", "hard"):
        d = [
            np.abs(apply_homography(sample_homography(rng, name, 640, 480), corners)[0] - corners)
            for _ in range(200)
        ]
        motion[name] = float(np.mean(d))
    assert motion["easy"] < motion["hard"]
    assert LEVELS["illum"] is LEVELS["illumination"]
    assert not LEVELS["illumination"].photometric.is_identity


def test_dataset_samples_and_occluded_fraction(photo_root: Path) -> None:
    cfg = PairConfig(height=128, width=160, num_points=96, data_root=str(photo_root))
    ds = make_pair_dataset("homography", "train", cfg, seed=3)
    hidden = []
    for i, sample in zip(range(40), ds, strict=False):
        assert sample["image1"].shape == (1, 128, 160) and sample["image1"].dtype == torch.float32
        assert sample["image2"].shape == (1, 128, 160)
        assert 0.0 <= float(sample["image1"].min()) and float(sample["image2"].max()) <= 1.0
        assert sample["points1"].shape == (96, 2) and sample["points2"].shape == (96, 2)
        assert sample["visible"].dtype == torch.bool
        p1 = sample["points1"].numpy()
        assert (p1 >= 0).all() and (p1[:, 0] <= 159).all() and (p1[:, 1] <= 127).all()
        assert np.isfinite(sample["points2"].numpy()).all()
        hidden.append(1.0 - sample["visible"].float().mean().item())
        assert i < 40
    assert 0.1 <= np.mean(hidden) <= 0.35


def test_exclude_occluded(photo_root: Path) -> None:
    cfg = PairConfig(
        height=128, width=128, num_points=64, include_occluded=False, data_root=str(photo_root)
    )
    ds = make_pair_dataset("homography", "train", cfg, seed=0)
    for i in range(10):
        assert ds.sample_numpy(i)["visible"].all()


def test_determinism_and_worker_split(photo_root: Path) -> None:
    cfg = PairConfig(height=96, width=128, num_points=32, num_samples=6, data_root=str(photo_root))
    a = make_pair_dataset("homography", "val", cfg, seed=5)
    b = make_pair_dataset("homography", "val", cfg, seed=5)
    c = make_pair_dataset("homography", "val", cfg, seed=6)
    sa, sb, sc = a.sample_numpy(2), b.sample_numpy(2), c.sample_numpy(2)
    for key in ("image1", "image2", "points1", "points2", "visible"):
        np.testing.assert_array_equal(sa[key], sb[key])
    assert not np.array_equal(sa["points1"], sc["points1"])
    single = [s["points1"] for s in a]
    # spawn, not fork: a forked worker can deadlock on locks cv2/torch threads held in the parent
    loader = torch.utils.data.DataLoader(
        a, batch_size=None, num_workers=2, multiprocessing_context="spawn"
    )
    multi = [s["points1"] for s in loader]
    assert len(single) == len(multi) == 6
    for x, y in zip(single, multi, strict=True):
        torch.testing.assert_close(x, y)


def test_rank_split(photo_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = PairConfig(height=64, width=64, num_points=8, num_samples=4, data_root=str(photo_root))
    ds = make_pair_dataset("homography", "train", cfg, seed=0)
    monkeypatch.setenv("WORLD_SIZE", "2")
    seen = []
    for rank in ("0", "1"):
        monkeypatch.setenv("RANK", rank)
        seen.append([s["points1"] for s in ds])
    assert len(seen[0]) == len(seen[1]) == 2
    assert not torch.equal(seen[0][0], seen[1][0])
    torch.testing.assert_close(seen[1][0], ds[1]["points1"])


def test_val_split_never_touches_train_photos(photo_root: Path) -> None:
    train = {p.resolve() for p in split_photos("train", photo_root)}
    val = {p.resolve() for p in split_photos("val", photo_root)}
    assert val and train and not (train & val)
    assert {p.parent.name for p in val} == set(SPLITS["val"])
    ds = make_pair_dataset("homography", "val", PairConfig(data_root=str(photo_root)), seed=0)
    assert {p.resolve() for p in ds._maker.photos.paths} == val


def test_shared_splits_are_disjoint() -> None:
    if not (SHARED / "photos").is_dir():
        pytest.skip(f"shared photos not found at {SHARED / 'photos'}")
    train = {p.name for p in split_photos("train", SHARED)}
    val = {p.name for p in split_photos("val", SHARED)}
    assert len(val) == 100 and len(train) == 328 and not (train & val)


def test_bad_input_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="photo data not found"):
        make_pair_dataset("homography", "train", PairConfig(data_root=str(tmp_path / "nope")))
    with pytest.raises(DataError, match="multiple of 32"):
        make_pair_dataset("homography", "train", PairConfig(height=100))
    with pytest.raises(DataError, match="unknown pair kind"):
        make_pair_dataset("video", "train")
    with pytest.raises(DataError, match="unknown split"):
        make_pair_dataset("homography", "test")
    with pytest.raises(DataError, match="unknown homography level"):
        make_pair_dataset("homography", "train", PairConfig(levels=("medium",)))
    (tmp_path / "photos" / "bsds_val").mkdir(parents=True)
    (tmp_path / "photos" / "bsds_val" / "broken.png").write_bytes(b"not a png")
    ds = make_pair_dataset("homography", "val", PairConfig(data_root=str(tmp_path)))
    with pytest.raises(DataError, match="broken.png"):
        ds.sample_numpy(0)


# --------------------------------------------------------------------------- primitives


def primitives_config(**kw) -> PairConfig:
    return PairConfig(height=192, width=256, num_points=128, **kw)


def test_primitives_motion_of_cube_and_background() -> None:
    ds = make_pair_dataset("primitives", "train", primitives_config(), seed=0)
    cube, background, hidden = [], [], []
    for i in range(12):
        s = ds.sample_numpy(i)
        d = np.linalg.norm(s["points2"] - s["points1"], axis=1)
        on_cube = s["layer"] >= 0
        cube.append(np.median(d[s["visible"] & on_cube]))
        background.append(np.median(d[s["visible"] & ~on_cube]))
        hidden.append(1.0 - s["visible"].mean())
        assert 0.1 < on_cube.mean() < 0.9
    assert 35.0 < np.median(cube) < 70.0
    assert 11.0 < np.median(background) < 22.0
    assert 0.05 < np.mean(hidden) < 0.4


def test_primitives_geometry_and_occlusion() -> None:
    from tracker.data.homography import Photometric

    cfg = primitives_config(jitter=Photometric())
    cfg.primitives.noise_std = 0.0
    ds = make_pair_dataset("primitives", "train", cfg, seed=1)
    covered = 0
    for i in range(6):
        s = ds.sample_numpy(i)
        v = s["visible"]
        p1, p2 = s["points1"][v], s["points2"][v]
        i1, i2 = s["image1"].astype(np.float32), s["image2"].astype(np.float32)
        a = cv2.remap(i1, p1[:, :1], p1[:, 1:], cv2.INTER_LINEAR)
        b = cv2.remap(i2, p2[:, :1], p2[:, 1:], cv2.INTER_LINEAR)
        assert np.median(np.abs(a - b)) < 8.0
        q2 = p2 + np.float32([2.0, 0.0])  # 2 px off: clearly worse
        c = cv2.remap(i2, q2[:, :1], q2[:, 1:], cv2.INTER_LINEAR)
        assert np.median(np.abs(a - c)) > 2 * np.median(np.abs(a - b))
        # background points hidden although inside image 2: covered by the cube
        inside = (
            (s["points2"] >= 0).all(1) & (s["points2"][:, 0] < 255) & (s["points2"][:, 1] < 191)
        )
        covered += int((~v & inside & (s["layer"] < 0)).sum())
    assert covered > 0


def test_primitives_without_occluded_points() -> None:
    ds = make_pair_dataset("primitives", "train", primitives_config(include_occluded=False), seed=2)
    for i in range(4):
        assert ds.sample_numpy(i)["visible"].all()


# --------------------------------------------------------------------------- rendered


def test_rendered_pairs_follow_the_renderer() -> None:
    from tracker.data.homography import Photometric

    cfg = PairConfig(height=96, width=128, num_points=64, jitter=Photometric(), num_samples=6)
    cfg.data_root = None
    ds = make_pair_dataset("rendered", "val", cfg, seed=0)
    errors = []
    for i, s in enumerate(ds):
        assert s["image1"].shape == (1, 96, 128) and s["points1"].shape == (64, 2)
        raw = ds.sample_numpy(i)
        v = raw["visible"]
        p1, p2 = raw["points1"][v], raw["points2"][v]
        a = cv2.remap(raw["image1"].astype(np.float32), p1[:, :1], p1[:, 1:], cv2.INTER_LINEAR)
        b = cv2.remap(raw["image2"].astype(np.float32), p2[:, :1], p2[:, 1:], cv2.INTER_LINEAR)
        errors.append(np.median(np.abs(a - b)))
    # same surface point: similar grey level (sensor noise, exposure change, resampling)
    assert np.median(errors) < 12.0
    assert len(errors) == 6
    np.testing.assert_array_equal(ds.sample_numpy(3)["points1"], ds.sample_numpy(3)["points1"])


def test_preview_cli_writes_png(tmp_path: Path) -> None:
    from tracker.data.__main__ import main

    out = tmp_path / "pairs.png"
    main(["--kind", "primitives", "--count", "2", "--size", "64", "96", "--points", "16",
          "--out", str(out)])  # fmt: skip
    image = cv2.imread(str(out))
    assert image is not None and image.shape == (128, 192, 3)


# --------------------------------------------------------------------------- cache


def test_pair_cache_round_trip_resume_and_errors(tmp_path: Path) -> None:
    from tracker.data.cache import CachedPairs, write_cache

    cfg = PairConfig(height=64, width=64, num_points=16)
    out = tmp_path / "cache"
    write_cache("primitives", "train", cfg, 3, 5, out, shard_size=2, progress=False)
    shards = sorted(out.glob("shard_*.npz"))
    assert [p.name for p in shards] == [f"shard_{i:05d}.npz" for i in range(3)]
    before = shards[1].read_bytes()
    shards[1].unlink()  # an interrupted run: the missing shard is written again, identically
    write_cache("primitives", "train", cfg, 3, 5, out, shard_size=2, progress=False)
    assert shards[1].read_bytes() == before

    cached = CachedPairs(out, cfg, seed=0)
    assert len(cached) == 5
    direct = make_pair_dataset("primitives", "train", cfg, seed=3)
    want = sorted(direct.sample_numpy(i)["points1"].tobytes() for i in range(5))
    stream = iter(cached)
    got = sorted(next(stream)["points1"].numpy().tobytes() for _ in range(5))
    assert got == want  # one epoch = every cached sample once

    with pytest.raises(DataError, match="other settings"):
        write_cache("primitives", "train", cfg, 4, 5, out, shard_size=2, progress=False)
    with pytest.raises(DataError, match="height"):
        CachedPairs(out, PairConfig(height=96, width=64, num_points=16), seed=0)
    shards[2].unlink()
    with pytest.raises(DataError, match="1 shards missing"):
        CachedPairs(out, cfg, seed=0)
    with pytest.raises(DataError, match="not a pair cache"):
        CachedPairs(tmp_path, cfg, seed=0)


def test_cache_cli_writes_and_refuses_other_settings(tmp_path: Path, capsys) -> None:
    from tracker.data.__main__ import main

    out = str(tmp_path / "c")
    args = ["cache", "--kind", "primitives", "--count", "3", "--size", "64", "64", "--out", out]
    main([*args, "--points", "16"])
    assert "complete" in capsys.readouterr().out
    assert len(list((tmp_path / "c").glob("shard_*.npz"))) == 1
    with pytest.raises(SystemExit, match="other settings"):
        main([*args, "--points", "8"])
