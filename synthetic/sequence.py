"""`render_sequence`: render a configured sequence into a TUM RGB-D style folder.

Layout written (see docs/synthetic.md)::

    rgb/<timestamp>.png     colour frames (BGR PNG, 8 bit)
    depth/<timestamp>.png   z-depth, uint16 metres * 5000, 0 = none
    rgb.txt, depth.txt      "timestamp filename" lists
    groundtruth.txt         timestamp tx ty tz qx qy qz qw (world_T_camera)
    camera.yaml             pinhole, no distortion
    exposure.txt            timestamp gain (the global exposure factor applied)
    synthetic.yaml          the config, scene layout and path statistics
"""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import yaml

from geometry.trajectory import Trajectory, write_tum
from synthetic.config import SyntheticConfig
from synthetic.errors import SyntheticFileError
from synthetic.photometric import ExposureCurve, apply_photometric, average_frames
from synthetic.scene import SyntheticScene
from synthetic.tracks import DEPTH_SCALE
from synthetic.trajectory_profiles import camera_path, path_stats

__all__ = ["render_sequence", "render_sequence_stats"]

GENERATOR = "synthetic"  # synthetic.yaml's generator tag: the package that rendered the files


def _prepare(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise SyntheticFileError(f"output path {str(out)!r} is a file; pass a folder")
    if out.is_dir() and any(out.iterdir()):
        if not (out / "synthetic.yaml").is_file():
            raise SyntheticFileError(
                f"output folder {str(out)!r} is not empty and holds no synthetic sequence; "
                "pass an empty or new folder (an earlier render there is replaced)"
            )
        for sub in ("rgb", "depth"):
            for f in (out / sub).glob("*.png"):
                f.unlink()
    (out / "rgb").mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(exist_ok=True)


# PNG encoding dominates the cost of writing a sequence; for noisy colour frames the
# "up" filter + Huffman-only coding is faster than the adaptive default, at the same size.
_PNG_RGB = [
    cv2.IMWRITE_PNG_COMPRESSION, 1,
    cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
    cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP,
]  # fmt: skip
_PNG_DEPTH = [cv2.IMWRITE_PNG_COMPRESSION, 1]


def _write_png(path: Path, image: np.ndarray) -> None:
    params = _PNG_DEPTH if image.dtype == np.uint16 else _PNG_RGB
    if not cv2.imwrite(str(path), image, params):
        raise SyntheticFileError(f"cannot write {path}; check the folder is writable and has space")


def _depth_u16(depth: np.ndarray) -> np.ndarray:
    d = np.where(np.isfinite(depth), depth * DEPTH_SCALE + 0.5, 0)
    return np.clip(d, 0, 65535).astype(np.uint16)


def render_frame(
    scene: SyntheticScene,
    path_poses,
    t: float,
    gain: float,
    config: SyntheticConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(image uint8 BGR, depth float32, pose) of the frame at time ``t``."""
    pose = path_poses(np.array([t]))[0]
    buf = scene.render_buffers(pose, config.antialias)
    n = config.motion_blur
    if n > 1:
        dt = config.shutter / config.fps
        offsets = (np.arange(n) / (n - 1) - 0.5) * dt
        subs = path_poses(t + offsets)
        img = average_frames([scene.render_buffers(p, config.antialias).image for p in subs])
    else:
        img = buf.image
    out = apply_photometric(img, gain, config.noise_sigma, rng)
    return out, buf.depth, pose


def render_sequence_stats(
    out_dir: str | Path, config: SyntheticConfig | None = None, progress: bool = False
) -> tuple[Path, dict]:
    """Render the sequence; return its folder and stats (frames, path length, times)."""
    c = (config or SyntheticConfig()).validate()
    out = Path(out_dir)
    t_start = time.perf_counter()
    scene = SyntheticScene.from_config(c)
    path = camera_path(c)
    t_scene = time.perf_counter() - t_start
    _prepare(out)
    (out / "synthetic.yaml").write_text(f"generator: {GENERATOR}\nstatus: incomplete\n")
    times = np.arange(c.frames) / c.fps
    stamps = c.start_time + times
    names = [f"{s:.6f}.png" for s in stamps]
    exposure = ExposureCurve(c.seed, c.resolved_exposure_variation, float(times[-1]) + 1.0)
    gains = exposure(times)
    poses = np.empty((c.frames, 4, 4))
    t_render = 0.0
    with ThreadPoolExecutor(max_workers=2) as pool:
        pending = []
        for i, t in enumerate(times):
            t0 = time.perf_counter()
            rng = np.random.default_rng([c.seed, 41, i])
            img, depth, poses[i] = render_frame(scene, path.poses, t, gains[i], c, rng)
            t_render += time.perf_counter() - t0
            pending.append(pool.submit(_write_png, out / "rgb" / names[i], img))
            if c.write_depth:
                pending.append(pool.submit(_write_png, out / "depth" / names[i], _depth_u16(depth)))
            if len(pending) > 16:  # bound memory, surface write errors early
                pending.pop(0).result()
            if progress and (i + 1) % 50 == 0:
                print(f"  {i + 1}/{c.frames} frames", flush=True)
        for f in pending:
            f.result()
    header = "# timestamp filename\n"
    (out / "rgb.txt").write_text(
        "# color images (synthetic)\n"
        + header
        + "".join(f"{s:.6f} rgb/{n}\n" for s, n in zip(stamps, names, strict=True))
    )
    if c.write_depth:
        (out / "depth.txt").write_text(
            f"# depth maps (synthetic): uint16, metres * {DEPTH_SCALE:g}, 0 = none\n"
            + header
            + "".join(f"{s:.6f} depth/{n}\n" for s, n in zip(stamps, names, strict=True))
        )
    else:
        (out / "depth.txt").unlink(missing_ok=True)
    write_tum(out / "groundtruth.txt", Trajectory(stamps, poses))
    (out / "camera.yaml").write_text(yaml.safe_dump(scene.camera.to_dict(), sort_keys=False))
    (out / "exposure.txt").write_text(
        "# timestamp gain\n"
        + "".join(f"{s:.6f} {g:.6f}\n" for s, g in zip(stamps, gains, strict=True))
    )
    elapsed = time.perf_counter() - t_start
    stats = {
        "frames": c.frames,
        **path_stats(poses, c.fps),
        "scene_build_s": t_scene,
        "render_s": t_render,
        "total_s": elapsed,
        "fps_total": c.frames / elapsed,
    }
    cfg = dataclasses.asdict(c)
    tex = c.textures
    if tex is not None:
        cfg["textures"] = str(tex) if isinstance(tex, (str, Path)) else [str(t) for t in tex]
    meta = {
        "generator": GENERATOR,
        "config": cfg,
        "depth_scale": DEPTH_SCALE,
        "boxes": [{k: float(v) for k, v in dataclasses.asdict(b).items()} for b in scene.boxes],
        # deterministic content only (no timings), so equal configs give identical files
        "stats": {
            k: round(float(stats[k]), 6)
            for k in ("path_length_m", "mean_speed_mps", "mean_rotation_dps")
        },
    }
    (out / "synthetic.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return out, stats


def render_sequence(out_dir: str | Path, config: SyntheticConfig | None = None) -> Path:
    """Render ``config`` (default: 300 frames, 640x480, handheld, seed 0) into ``out_dir``.

    Returns the folder, which ``vo_front.sequences.open_sequence`` reads as a TUM
    sequence with GT on every frame. Deterministic: same config -> identical files.
    """
    return render_sequence_stats(out_dir, config)[0]
