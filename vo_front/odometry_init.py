"""Map initialisation of :class:`vo_front.odometry.Odometry` (step 2 of its docstring).

:class:`Initializer` works on the odometry's :class:`~vo_front.odometry_base.MapState`: it
keeps the frames that wait for parallax, builds the first map from two of them, poses every
waiting frame on it and hands over to tracking. From the odometry it needs PnP against the
map, the smoother's start, the re-localisation of frames and the noise factor on the pixel
thresholds, passed to it as functions.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from geometry import epipolar
from geometry.smoother import SmootherConfig, bundle_adjust
from geometry.so3 import rotation_angle, se3_inverse
from vo_front.odometry_base import (
    MapState,
    OdometryConfig,
    View,
    match_ids,
)

__all__ = ["FirstMap", "InitStep", "Initializer"]


class InitStep(NamedTuple):
    """One frame's outcome while initialising (the odometry makes its result from it)."""

    pose: np.ndarray
    inliers: np.ndarray
    is_keyframe: bool
    state: str
    message: str


@dataclass
class FirstMap:
    """A candidate first map: the two-view pose it came from, the window's poses and the
    landmarks, the tracks it keeps, and how well the window's frames fit it."""

    rel: epipolar.RelativePose
    poses: dict[int, np.ndarray]
    landmarks: dict[int, np.ndarray]
    inliers: np.ndarray  # this frame's tracks still in
    good: np.ndarray  # matches of the pair triangulated
    ray_angle: float  # median ray angle of the pair's inliers (deg)
    # reprojection error (px) of the pair's landmarks in the posed window frames, by (frame,
    # track id)
    errors: dict[tuple[int, int], float]

    def fit_px(self, other: FirstMap) -> tuple[float, float]:
        """Median reprojection error (px) of this map and of ``other`` over the observations
        either has of its pair's landmarks, an observation a map lacks (a track it did not
        triangulate, a frame it did not pose) counting as infinite: a wrong map that keeps
        only the tracks that fit it is not favoured."""
        keys = self.errors.keys() | other.errors.keys()
        if not keys:
            return float("inf"), float("inf")
        mine = np.median([self.errors.get(k, np.inf) for k in keys])
        theirs = np.median([other.errors.get(k, np.inf) for k in keys])
        return float(mine), float(theirs)


def _angle_between(u: np.ndarray, v: np.ndarray) -> float:
    """Angle (deg) between two translation directions, t and -t alike."""
    c = abs(float(u @ v)) / (np.linalg.norm(u) * np.linalg.norm(v))
    return float(np.degrees(np.arccos(min(c, 1.0))))


class Initializer:
    """Waiting for parallax, the first map, and posing the frames of the waiting window."""

    def __init__(
        self,
        state: MapState,
        config: OdometryConfig,
        smoother_config: SmootherConfig,
        focal: float,
        *,
        pnp: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[bool, np.ndarray, np.ndarray]],
        start_smoother: Callable[[list[int]], str],
        relocalize: Callable[[list[View], int], None],
        threshold_factor: Callable[[], float],
    ):
        """``pnp(ids, nrm, guess)``: (ok, world_T_camera, inlier mask) against the map's
        landmarks; ``start_smoother(keys)``: a new smoother over those keyframes, its message;
        ``relocalize(views, index)``: PnP those frames (but frame ``index``) again;
        ``threshold_factor()``: the factor on the pixel thresholds for the track noise."""
        self.map = state
        self.config = config
        self.smoother_config = smoother_config
        self.focal = focal
        self._pnp = pnp
        self._start_smoother = start_smoother
        self._relocalize = relocalize
        self._threshold_factor = threshold_factor
        self._last_two_view: tuple | None = None  # last two-view pose tried: ref, R, t, ids, xy

    def update(self, index, timestamp, ids, nrm, inliers, timings) -> InitStep:
        """Frame ``index`` while no map exists: wait, or build the first map."""
        cfg = self.config
        if inliers.sum() < cfg.min_tracks:  # blind: no keyframe, the window waits
            pose = self.map.last_pose.copy()
            self.map.add_frame(timestamp, pose, None)
            msg = (
                f"lost: {int(inliers.sum())} usable tracks of {cfg.min_tracks}; waiting for"
                " tracks to initialise"
            )
            return InitStep(pose, inliers, False, "lost", msg)
        if self.map.init_key is None:
            pose = self.map.last_pose.copy()
            self.map.add_frame(timestamp, pose, None)
            self.map.init_key = self.map.new_keyframe(index, pose, ids[inliers], nrm[inliers])
            note = self.map.reinit_note or "first keyframe; waiting for parallax"
            return InitStep(pose, inliers, True, "initializing", note)
        # the window holds at most init_max_frames frames, this one included: trim it before
        # the reference is chosen, so the reference (and every frame it is posed with) stays
        # in the window until the map is built from it
        keep = cfg.init_max_frames - 1
        self.map.pending = self.map.pending[-keep:] if keep else []
        ref = self._init_reference(ids, inliers)
        if ref is None:
            return self._restart_init(index, timestamp, ids, nrm, inliers)
        ref_index, ref_ids, ref_nrm, ia, ib = ref
        ref_pose = self.map.frames[ref_index].pose
        n1, n2 = ref_nrm[ia], nrm[ib]
        rot = epipolar.fit_rotation(n1, n2)
        flow = np.median(np.linalg.norm(n1 - n2, axis=1)) * self.focal
        residual = np.median(rot.residual) * self.focal
        # pose while waiting: rotation only about the reference (never invented translation)
        pose = ref_pose.copy()
        if flow >= cfg.stationary_flow_px:
            pose[:3, :3] = ref_pose[:3, :3] @ rot.R.T
        self.map.add_frame(timestamp, pose, None)
        self.map.pending.append((index, ids[inliers].copy(), nrm[inliers].copy()))
        parallax_deg = np.rad2deg(residual / self.focal)
        if parallax_deg < cfg.init_gate_parallax_deg:
            state, what = "initializing", "too little parallax"
            if flow < cfg.stationary_flow_px:
                state, what = "stationary", "stationary"
            elif (
                residual < cfg.rotation_parallax_px
                and np.degrees(rotation_angle(rot.R)) > cfg.rotation_min_deg
            ):
                state, what = "rotation", "rotation only"
            msg = (
                f"initializing: {what}, rotation-compensated parallax {parallax_deg:.2f} deg"
                f" of {cfg.init_gate_parallax_deg}"
            )
            return InitStep(pose, inliers, False, state, msg)
        tic = time.perf_counter()
        ess = epipolar.estimate_essential(n1, n2, cfg.ransac_threshold_px, self.focal)
        if not ess.success:
            return InitStep(pose, inliers, False, "initializing", ess.message)
        thr = cfg.ransac_threshold_px / self.focal * 2  # pose refinement's inlier threshold
        rel = epipolar.recover_pose(ess.E, n1, n2, ess.inliers, inlier_threshold=thr, adaptive=True)
        rel_from, candidates = "ransac", []
        if rel.success and cfg.init_multistart:
            rel, rel_from, candidates = self._init_best_pose(
                rel, ref_index, rot.R, ids[ib], n1, n2, thr
            )
        timings["essential"] = timings.get("essential", 0.0) + 1e3 * (time.perf_counter() - tic)
        if not rel.success:
            return InitStep(pose, inliers, False, "initializing", rel.message)
        sigma_e, sigma_r = self._model_sigmas(rel, n1, n2)
        if not sigma_r > cfg.init_min_model_ratio * sigma_e:
            state = (
                "rotation"
                if np.degrees(rotation_angle(rot.R)) > cfg.rotation_min_deg
                else "initializing"
            )
            msg = (
                f"initializing: a rotation explains the tracks (residual sigma {sigma_r:.2f} px"
                f" vs {sigma_e:.2f} px with a translation, ratio below {cfg.init_min_model_ratio})"
            )
            return InitStep(pose, inliers, False, state, msg)
        scale, scale_note = self._init_scale(timestamp, self.map.frames[ref_index].timestamp)
        pair = (ref_index, ref_ids, ia, ib, n1, n2, index, ids, nrm)
        fmap = self._first_map(rel, scale, pair, inliers, timings)
        if isinstance(fmap, str):
            return InitStep(pose, inliers, False, "initializing", fmap)
        if cfg.init_multiview_ratio > 0:
            rival = self._best_rival(fmap, candidates, scale, pair, inliers, timings)
            if rival is not None:
                name, (fit, held) = rival[0], rival[1]
                rel_from = f"{name} (window fit {fit:.3f} px vs {held:.3f} px)"
                fmap = rival[2]
        inliers[:] = fmap.inliers
        key, smsg = self._accept_first_map(fmap, pair, ref_nrm, inliers)
        good, ray_angle = fmap.good, fmap.ray_angle
        msg = (
            f"initialised: {int(good.sum())} landmarks, median ray angle {ray_angle:.2f} deg,"
            f" residual sigma {sigma_e:.2f} px vs {sigma_r:.2f} px rotation-only{scale_note}{smsg}"
        )
        if rel_from != "ransac":
            msg += f"; two-view pose refined from {rel_from}"
        self.map.reinit_note = ""
        return InitStep(self.map.keyframes[key].pose, inliers, True, "tracking", msg)

    def _init_reference(self, ids, inliers):
        """Oldest frame of the initialisation window sharing enough tracks with this frame.

        Candidates are the first keyframe and the frames seen since; returns ``(frame index,
        ids, normalized, ia, ib)`` with matches ``ids_ref[ia] == ids[ib]``, or None when even
        the newest candidate shares fewer than ``min_tracks``.
        """
        cfg = self.config
        kf0 = self.map.keyframes[self.map.init_key]
        cands = [(kf0.frame, kf0.ids, kf0.normalized)] + self.map.pending
        need = max(cfg.min_tracks, int(1.5 * cfg.init_min_landmarks))
        good_ids = ids[inliers]
        best = None
        for index, rids, rnrm in cands:
            ia, jb = match_ids(rids, good_ids)
            ib = np.flatnonzero(inliers)[jb]
            if len(ib) >= need:
                return index, rids, rnrm, ia, ib
            if len(ib) >= cfg.min_tracks and (best is None or len(ib) > len(best[4])):
                best = (index, rids, rnrm, ia, ib)
        return best

    def _restart_init(self, index, timestamp, ids, nrm, inliers) -> InitStep:
        pose = self.map.last_pose.copy()
        self.map.add_frame(timestamp, pose, None)
        self.map.pending = []
        self.map.init_key = self.map.new_keyframe(index, pose, ids[inliers], nrm[inliers])
        msg = "initializing: too few tracks left in the initialisation window; new first keyframe"
        return InitStep(pose, inliers, True, "initializing", msg)

    def _init_best_pose(self, rel, ref_index, rotation, ids, n1, n2, threshold):
        """RANSAC's two-view pose or the previous frame's against the same reference (turned
        by the rotation between the two frames, refined), whichever fits better, or a clearly
        better-scoring one refined from the rotation-only fit
        (:func:`geometry.epipolar.best_relative_pose`). Returns that pose, its source and
        every candidate."""
        previous = None
        last = self._last_two_view
        if last is not None and last[0] == ref_index:
            _, R, t, last_ids, last_nrm = last
            ia, ib = match_ids(last_ids, ids)
            if len(ia) >= self.config.min_tracks:
                step = epipolar.fit_rotation(last_nrm[ia], n2[ib]).R  # previous -> this frame
                previous = ("the previous frame's pose", step @ R, step @ t)
        candidates = epipolar.relative_pose_candidates(
            rel, n1, n2, threshold, rotation=rotation, incumbent=previous
        )
        rel, rel_from = epipolar.choose_relative_pose(
            rel, candidates, incumbent=previous[0] if previous else None
        )
        self._last_two_view = (ref_index, rel.R, rel.t, ids, n2)
        return rel, rel_from, candidates

    def _model_sigmas(self, rel, n1: np.ndarray, n2: np.ndarray) -> tuple[float, float]:
        """Robust track-noise sigmas (px) under the essential and the rotation-only model, over
        every finite match (no inlier selection, which would favour E): the Sampson distance is
        ~|N(0, s^2)| (median 0.674 s), the rotation's transfer error a 2-D error with noise in
        both views (median 1.665 s)."""
        m = np.all(np.isfinite(n1), axis=1) & np.all(np.isfinite(n2), axis=1)
        E = epipolar.essential_from_pose(rel.R, rel.t)
        sampson = np.abs(epipolar.sampson_error(E, n1[m], n2[m]))
        sigma_e = float(np.median(sampson)) * self.focal / 0.6745
        sigma_r = float(np.median(epipolar.fit_rotation(n1[m], n2[m]).residual)) * self.focal
        return sigma_e, sigma_r / 1.665

    def _init_scale(self, timestamp: float, ref_timestamp: float) -> tuple[float, str]:
        """Length of the initial baseline: 1 for the first map; after a loss, the old speed."""
        if not self.map.reinit_note:
            return 1.0, ""
        dt = timestamp - ref_timestamp
        scale = self.map.scale_hint * dt if self.map.scale_hint is not None else np.nan
        if not np.isfinite(scale) or scale <= 0:
            return 1.0, "; new map scale NOT aligned to the previous one (no speed estimate)"
        return float(scale), "; scale aligned to the previous map by its last speed"

    def _first_map(self, rel, scale, pair, inliers, timings, gate=True) -> FirstMap | str:
        """The map the two-view pose ``rel`` makes: landmarks triangulated from the pair, every
        frame of the window posed by PnP and (``init_bundle_adjust``) bundle-adjusted. Leaves
        the odometry's landmarks as they were; returns why not where the pose fails the
        gates (ray angle, unless not ``gate``; landmark count)."""
        cfg = self.config
        ref_index, ref_ids, ia, ib, n1, n2, index, ids, nrm = pair
        ref_pose = self.map.frames[ref_index].pose
        T21 = rel.T  # current_T_reference
        T21[:3, 3] *= scale
        tri = epipolar.triangulate(
            np.eye(4)[:3],
            T21[:3],
            n1,
            n2,
            cfg.triangulation_max_error_px / self.focal,
            cfg.triangulation_parallax_deg,
        )
        good = tri.valid & rel.inliers
        in_front = tri.parallax[rel.inliers & (tri.depth > 0)]  # none: no parallax to judge
        ray_angle = float(np.rad2deg(np.median(in_front))) if len(in_front) else 0.0
        if gate and not ray_angle >= cfg.init_min_parallax_deg:
            return (
                f"initializing: too little parallax, median ray angle {ray_angle:.2f} deg"
                f" of {cfg.init_min_parallax_deg}"
            )
        if good.sum() < cfg.init_min_landmarks:
            return f"initializing: only {int(good.sum())} landmarks of {cfg.init_min_landmarks}"
        inliers = inliers.copy()
        inliers[ib[~rel.inliers]] = False
        pts_w = tri.points[good] @ ref_pose[:3, :3].T + ref_pose[:3, 3]
        kept = self.map.landmarks
        self.map.landmarks = dict(kept)
        try:
            for tid, X in zip(ref_ids[ia[good]], pts_w, strict=True):
                self.map.landmarks[int(tid)] = X
            # every frame of the window gets a pose: PnP, extending the map backwards in time
            poses = {ref_index: ref_pose, index: ref_pose @ se3_inverse(T21)}
            poses = self._resolve_window(poses, ids, nrm, inliers)
            if cfg.init_bundle_adjust and len(poses) > 2:
                tic = time.perf_counter()
                poses = self._adjust_window(poses, ref_index, index, ids[inliers], nrm[inliers])
                timings["bundle_adjust"] = timings.get("bundle_adjust", 0.0) + 1e3 * (
                    time.perf_counter() - tic
                )
            tracks = {int(t) for t in ref_ids[ia[good]]}
            errors = self._window_errors(poses, index, ids[inliers], nrm[inliers], tracks)
            return FirstMap(rel, poses, self.map.landmarks, inliers, good, ray_angle, errors)
        finally:
            self.map.landmarks = kept

    def _resolve_window(
        self, poses: dict[int, np.ndarray], ids: np.ndarray, nrm: np.ndarray, inliers: np.ndarray
    ) -> dict[int, np.ndarray]:
        """Poses of the initialisation window's frames by PnP against the new landmarks.

        ``poses`` holds the two frames the map was built from (the current one is ``ids``,
        ``nrm``). Frames are visited newest first; one whose tracks have too few landmarks gets
        more, triangulated from the frames already posed (short tracks die before the map
        exists, so the map is extended backwards in time).
        """
        cfg = self.config
        views = self._window_views()
        cur = max(poses)
        views[cur] = (ids[inliers], nrm[inliers])
        known = {i: views[i] for i in poses}
        for j in sorted(views, reverse=True):
            if j in poses:
                continue
            vid, vnrm = views[j]
            ok, T, _ = self._pnp(vid, vnrm, self.map.frames[j].pose)
            # too few landmarks: triangulate more, at the keyframes' least ray angle, then
            # at the refill's (a fast pan of a far scene: short tracks, small angles)
            for parallax in (cfg.triangulation_parallax_deg, cfg.refill_parallax_deg):
                if ok:
                    break
                self._extend_map(vid, known, poses, parallax)
                ok, T, _ = self._pnp(vid, vnrm, self.map.frames[j].pose)
            if ok:
                poses[j] = T
                known[j] = views[j]
        return poses

    def _extend_map(
        self, ids: np.ndarray, known: dict, poses: dict[int, np.ndarray], parallax_deg: float
    ) -> None:
        """Triangulate tracks in ``ids`` without a landmark from the posed frames that saw them
        (ray angle at least ``parallax_deg``)."""
        cfg = self.config
        todo = {int(i) for i in ids if int(i) not in self.map.landmarks}
        if not todo or len(known) < 2:
            return
        near = min(known)  # the posed frame closest in time: shares most tracks
        ids_n, nrm_n = known[near]
        for far in sorted(known, reverse=True):  # widest baseline first
            if far == near or not todo:
                continue
            ids_f, nrm_f = known[far]
            ia, ib = match_ids(ids_n, ids_f)
            keep = np.array([int(i) in todo for i in ids_n[ia]], dtype=bool)
            ia, ib = ia[keep], ib[keep]
            if len(ia) == 0:
                continue
            tri = epipolar.triangulate(
                se3_inverse(poses[near])[:3],
                se3_inverse(poses[far])[:3],
                nrm_n[ia],
                nrm_f[ib],
                cfg.triangulation_max_error_px * self._threshold_factor() / self.focal,
                parallax_deg,
            )
            for k in np.flatnonzero(tri.valid):
                tid = int(ids_n[ia[k]])
                self.map.landmarks[tid] = tri.points[k]
                todo.discard(tid)

    def _adjust_window(self, poses, ref_index, index, ids, nrm) -> dict[int, np.ndarray]:
        """Bundle adjustment of the window's posed frames and landmarks (fixes the two-view
        ambiguity of a small initial baseline); the reference stays, the first baseline keeps
        its length."""
        views = self._window_views()
        views[index] = (ids, nrm)
        obs = []
        for f in poses:
            vid, vnrm = views[f]
            for tid, uv in zip(vid, vnrm, strict=True):
                if int(tid) in self.map.landmarks:
                    obs.append((f, int(tid), uv))
        poses, self.map.landmarks = bundle_adjust(
            poses,
            self.map.landmarks,
            obs,
            self.focal,
            fixed=ref_index,
            scale_pair=(ref_index, index),
            config=self.smoother_config,
        )
        return poses

    def _window_errors(self, poses, index, ids, nrm, tracks) -> dict[tuple[int, int], float]:
        """Reprojection error (px) of the landmarks of ``tracks`` (ids) in each posed window
        frame, by (frame, track id); inf behind the camera."""
        views = self._window_views()
        views[index] = (ids, nrm)
        errors = {}
        for f, T in poses.items():
            vid, vnrm = views[f]
            sel = np.array([int(t) in tracks for t in vid], dtype=bool)
            mapped, err = self.map.reprojection_errors(T, vid[sel], vnrm[sel])
            for tid, e in zip(vid[sel][mapped], err, strict=True):
                errors[(f, int(tid))] = float(e) * self.focal
        return errors

    def _best_rival(self, first, candidates, scale, pair, inliers, timings):
        """A two-view pose that lost on the pair but fits the whole window better.

        Two views can leave the translation ambiguous: a pose tens of degrees off can fit the
        pair about as well as the truth. Every other candidate within
        ``init_multiview_ratio`` of the chosen pose's median Sampson error, and with its
        translation more than ``init_multiview_min_deg`` from the poses already tried, makes
        its own map; one whose window frames fit its pair's landmarks clearly better
        (:meth:`FirstMap.fit_px` below ``init_multiview_margin`` x the other's) replaces the
        map to beat. Returns ``(source, (its fit, the beaten map's fit), map)`` or None.
        """
        cfg = self.config
        chosen_cost = next((c.cost for c in candidates if c.pose is first.rel), None)
        if chosen_cost is None:
            return None
        tried = [first.rel.t]
        best = None
        for c in sorted(candidates, key=lambda c: c.cost):
            if c.cost > cfg.init_multiview_ratio * chosen_cost:
                break
            if min(_angle_between(c.pose.t, t) for t in tried) < cfg.init_multiview_min_deg:
                continue
            tried.append(c.pose.t)
            rival = self._first_map(c.pose, scale, pair, inliers, timings, gate=False)
            if isinstance(rival, str):
                continue
            beat = best[2] if best else first
            fit, held = rival.fit_px(beat)
            if fit < cfg.init_multiview_margin * held:
                best = (c.name, (fit, held), rival)
        return best

    def _accept_first_map(self, fmap: FirstMap, pair, ref_nrm, inliers) -> tuple[int, str]:
        """Make ``fmap`` the map: the window's frames take its poses, the reference, the
        current frame and some frames between become keyframes, the smoother starts.
        Returns the current frame's keyframe and the smoother's message."""
        cfg = self.config
        ref_index, ref_ids, _, _, _, _, index, ids, nrm = pair
        self.map.landmarks = fmap.landmarks
        poses = fmap.poses
        kf0 = self.map.keyframes[self.map.init_key]
        if kf0.frame != ref_index and kf0.frame in poses:
            # keep the window's first frame where it was (identity, or the pose before a loss)
            anchor = kf0.pose @ se3_inverse(poses[kf0.frame])
            poses = {i: anchor @ T for i, T in poses.items()}
            R, t = anchor[:3, :3], anchor[:3, 3]
            self.map.landmarks = {tid: R @ X + t for tid, X in self.map.landmarks.items()}
        for i, T in poses.items():
            self.map.frames[i].pose = T.copy()
        if ref_index == kf0.frame:
            first = self.map.init_key
        else:
            first = self.map.new_keyframe(ref_index, poses[ref_index], ref_ids, ref_nrm)
        self.map.keyframes[self.map.init_key].pose = self.map.frames[kf0.frame].pose.copy()
        self.map.keyframes[first].pose = poses[ref_index].copy()
        # frames between the two become keyframes too (evenly spaced, as many as the lag
        # allows) so that the smoother starts with the window's multi-view constraints
        views = {i: (a, b) for i, a, b in self.map.pending}
        between = sorted(i for i in poses if ref_index < i < index and i in views)
        room = min(self.config.init_window_keyframes, self.smoother_config.lag_keyframes - 2)
        if len(between) > room:
            between = [between[int(j)] for j in np.linspace(0, len(between) - 1, room)]
        keys = [first]
        for i in between:
            keys.append(self.map.new_keyframe(i, poses[i], *views[i]))
        key = self.map.new_keyframe(index, poses[index], ids[inliers], nrm[inliers])
        keys.append(key)
        for i in poses:
            fr = self.map.frames[i]
            if fr.keyframe is None:
                ref_key = max((k for k in keys if self.map.keyframes[k].frame <= i), default=first)
                fr.ref = ref_key
                fr.rel = se3_inverse(self.map.keyframes[ref_key].pose) @ fr.pose
        smsg = self._start_smoother(keys)
        if self.config.relocalize_after_smoothing:  # window frames follow the smoothed map
            waiting = [v for v in self.map.pending if self.map.frames[v[0]].keyframe is None]
            self._relocalize(waiting, index)
        mapped = sum(int(t) in self.map.landmarks for t in ids[inliers])
        if mapped < cfg.refill_min_landmarks:  # the map refill is due: give it first views
            self._remember_window_views(poses)
        self.map.pending = []
        self.map.initialized = True
        self.map.map_start = self.map.init_key
        return key, smsg

    def _remember_window_views(self, poses: dict[int, np.ndarray]) -> None:
        """The oldest posed view of each initialisation-window track without a landmark is its
        first view: the map refill triangulates it from there on the next frames (in a fast
        pan the first map's tracks leave before keyframes make new landmarks)."""
        views = self._window_views()
        for i in sorted(f for f in poses if f in views):
            ids, nrm = views[i]
            self.map.remember_first_views(ids, nrm, np.ones(len(ids), bool), frame=i)

    def _window_views(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Frame index -> (track ids, normalised xy) of the initialisation window: the first
        keyframe and the frames waiting since."""
        kf0 = self.map.keyframes[self.map.init_key]
        views = {kf0.frame: (kf0.ids, kf0.normalized)}
        views.update({i: (a, b) for i, a, b in self.map.pending})
        return views
