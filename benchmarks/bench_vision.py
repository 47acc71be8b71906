"""Vision throughput and accuracy: child-camera frames rendered and read by the detector, per family; prints JSON.

Per fiducial family, on one core (``cv2.setNumThreads(1)``; Mesa's rasteriser on one thread,
``LP_NUM_THREADS=1`` unless set): frames per second of the fast renderer plus the detector
(detect and pose) and of MuJoCo's offscreen renderer plus the detector, over the same random
poses, each also without the detector, (camera 0.6-2 m above the deck, offsets up to 0.2 x height, tilt up to 10 deg, any yaw),
and their ratio; and the detector's pose error on fast-path frames with sensor noise at 1 m
(median marker position error, cm, and rotation error, deg, over ``--accuracy-poses`` random
poses: offsets up to 0.1 m, tilt up to 5 deg, any yaw).

Targets (issue 12): >= 100 frames/s per core for the fast path with detection; median pose
error at 1 m < 1 cm and < 1 deg.

    .venv/bin/python benchmarks/bench_vision.py [--frames 300 --mujoco-frames 60 --accuracy-poses 200]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time

os.environ.setdefault("LP_NUM_THREADS", "1")  # before any GL context: one rasteriser thread

import cv2
import numpy as np

from skydock.autonomy.vision.detector import FiducialDetector
from skydock.autonomy.vision.fiducial import marker_pose_deck
from skydock.bench import machine_info
from skydock.config import SkydockConfig
from skydock.vision.render import FastRenderer, camera_pose
from skydock.vision.render_mujoco import MujocoCameraRenderer
from skydock.vision_config import FAMILIES

TARGET_FPS = 100.0
TARGET_POSITION_CM = 1.0
TARGET_ROTATION_DEG = 1.0


def _config(family: str) -> SkydockConfig:
    cfg = SkydockConfig()
    fid = dataclasses.replace(cfg.vision.fiducial, family=family)
    return dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, fiducial=fid))


def _poses(rng: np.random.Generator, n: int, z_lo: float, z_hi: float, lateral: float, tilt_deg: float) -> list:
    out = []
    for _ in range(n):
        z = rng.uniform(z_lo, z_hi)
        r, a = rng.uniform(0.0, lateral * z), rng.uniform(0.0, 2.0 * math.pi)
        t, d = math.radians(rng.uniform(0.0, tilt_deg)), rng.uniform(0.0, 2.0 * math.pi)
        out.append(
            camera_pose(
                r * math.cos(a), r * math.sin(a), z, t * math.cos(d), t * math.sin(d), rng.uniform(-math.pi, math.pi)
            )
        )
    return out


def _rate(render, detector: FiducialDetector, poses: list) -> tuple[float, float]:
    """(frames/s of render + detect + pose, fraction of frames with a pose)."""
    found = 0
    t0 = time.perf_counter()
    for R, p in poses:
        d = detector.detect(render(R, p))
        if d is not None and detector.estimate_pose(d) is not None:
            found += 1
    return len(poses) / (time.perf_counter() - t0), found / len(poses)


def _render_rate(render, poses: list) -> float:
    """Frames/s of rendering alone (where the time of render + detect goes)."""
    t0 = time.perf_counter()
    for R, p in poses:
        render(R, p)
    return len(poses) / (time.perf_counter() - t0)


def _accuracy(cfg: SkydockConfig, fast: FastRenderer, detector: FiducialDetector, n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    R_D_M, p_D_M = marker_pose_deck(cfg.vision.fiducial)
    pos_err, rot_err = [], []
    for R, p in _poses(rng, n, 1.0, 1.0, 0.1, 5.0):
        d = detector.detect(fast.render(R, p, rng=rng))
        pose = detector.estimate_pose(d) if d is not None else None
        if pose is None:
            continue
        t_true, R_true = R.T @ (p_D_M - p), R.T @ R_D_M
        pos_err.append(100.0 * float(np.linalg.norm(pose.t_C_M_m - t_true)))
        c = 0.5 * (np.trace(R_true.T @ pose.R_C_M) - 1.0)
        rot_err.append(math.degrees(math.acos(float(np.clip(c, -1.0, 1.0)))))
    med_p = float(np.median(pos_err)) if pos_err else float("nan")
    med_r = float(np.median(rot_err)) if rot_err else float("nan")
    return {
        "poses": n,
        "with_pose": len(pos_err),
        "median_position_error_cm": round(med_p, 3),
        "median_rotation_error_deg": round(med_r, 3),
        "p90_position_error_cm": round(float(np.percentile(pos_err, 90)), 3) if pos_err else None,
        "p90_rotation_error_deg": round(float(np.percentile(rot_err, 90)), 3) if rot_err else None,
        "meets_target": bool(med_p < TARGET_POSITION_CM and med_r < TARGET_ROTATION_DEG),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="fast-path frames per family")
    ap.add_argument("--mujoco-frames", type=int, default=60, help="MuJoCo frames per family")
    ap.add_argument("--accuracy-poses", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    report: dict = {
        "benchmark": "vision",
        "machine": machine_info(),
        "lp_num_threads": os.environ.get("LP_NUM_THREADS"),
        "mujoco_gl": os.environ.get("MUJOCO_GL", "egl"),
        "targets": {
            "fast_fps_per_core": TARGET_FPS,
            "median_position_error_cm": TARGET_POSITION_CM,
            "median_rotation_error_deg": TARGET_ROTATION_DEG,
        },
        "families": {},
    }
    for k, family in enumerate(FAMILIES):
        cfg = _config(family)
        fast = FastRenderer(cfg)
        detector = FiducialDetector(cfg.vision, fast.camera)
        rng = np.random.default_rng(args.seed + k)
        poses = _poses(rng, args.frames, 0.6, 2.0, 0.2, 10.0)
        _rate(fast.render, detector, poses[:10])  # warm up
        fast_fps, fast_found = _rate(fast.render, detector, poses)
        fast_render_fps = _render_rate(fast.render, poses)
        with MujocoCameraRenderer(cfg) as mj:
            _rate(mj.render, detector, poses[:3])
            mj_fps, mj_found = _rate(mj.render, detector, poses[: args.mujoco_frames])
            mj_render_fps = _render_rate(mj.render, poses[: args.mujoco_frames])
        report["families"][family] = {
            "fast_fps": round(fast_fps, 1),
            "fast_render_only_fps": round(fast_render_fps, 1),
            "mujoco_render_only_fps": round(mj_render_fps, 1),
            "fast_pose_fraction": round(fast_found, 3),
            "mujoco_fps": round(mj_fps, 1),
            "mujoco_pose_fraction": round(mj_found, 3),
            "fast_over_mujoco": round(fast_fps / mj_fps, 1),
            "fast_meets_target": bool(fast_fps >= TARGET_FPS),
            "accuracy_1m": _accuracy(cfg, fast, detector, args.accuracy_poses, args.seed + 100 + k),
        }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
