"""Long generated scenes (an hour and more) in bounded memory, for the soak benchmark.

``crowdtrack synth`` builds a dense :class:`~crowdtrack.scenes.motion.Motion`
(``(F, N, 2)`` positions of every person ever present, plus headings and
velocities of the same shape) before rendering. An hour of a crowd with steady
arrivals and departures has ``N`` in the tens of thousands: 36,000 frames x
13,000 people x 16 bytes is 7.5 GB for the positions alone. This module runs the
same simulator (:class:`crowdtrack.scenes.crowd._Crowd`: the preset's geometry,
spawning at the entries to keep ``people`` in the image, leaving at the exits)
and records it sparsely (who is simulated in each frame and where), then renders
with the same :class:`~crowdtrack.scenes.render.Renderer` chunk by chunk: each
chunk gets a dense Motion of only the people present in it, and the renderer's
per-person appearance (clothing, hair, bag, gait phase, shape) and per-frame
drifts (gain, light cloud, camera jitter) are drawn once for the whole scene and
sliced per chunk, so a person looks the same from entering to leaving.

What differs from ``crowdtrack synth`` (said so in docs/LIFECYCLE.md): the camera
jitter is a pinned random walk per block of ``JITTER_BLOCK`` frames (one walk
over the hour would be normalised to almost no frame-to-frame motion), and the
light cloud bounces inside the image instead of drifting out of it after a minute.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

__all__ = ["JITTER_BLOCK", "block_jitter", "bounce", "write_long_scene"]

#: frames per pinned random-walk block of camera jitter (the presets' default length)
JITTER_BLOCK = 300

#: frames rendered per chunk (each chunk's dense arrays are chunk x its people)
CHUNK = 500


def bounce(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``x`` folded into ``[lo, hi]`` by reflection at both ends (a triangle wave)."""
    span = hi - lo
    if span <= 0:
        return np.full_like(x, lo, dtype=np.float64)
    y = np.mod(np.asarray(x, np.float64) - lo, 2 * span)
    return lo + np.where(y > span, 2 * span - y, y)


def block_jitter(frames: int, px: float, rng: np.random.Generator,
                 block: int = JITTER_BLOCK) -> np.ndarray:
    """``(frames, 2)`` camera jitter, px: a smoothed random walk pinned to 0 at both ends
    of every ``block`` frames, scaled to a standard deviation of ``px`` per block."""
    out = np.zeros((frames, 2))
    for b0 in range(0, frames, block):
        n = min(block, frames - b0)
        if n < 3:
            continue
        walk = np.cumsum(rng.normal(0, 1, (n, 2)), axis=0)
        if n >= 9:
            walk = cv2.GaussianBlur(walk, (1, 9), 0)
        walk -= walk[:1]  # pinned after smoothing, so the blocks join at exactly 0
        walk -= np.linspace(0, 1, n)[:, None] * walk[-1:]
        out[b0:b0 + n] = walk / (walk.std(axis=0, keepdims=True) + 1e-9) * px
    return out


def _simulate(preset: str, people: int, frames: int, width: int, height: int,
              target_size: float, fps: float, seed: int, progress) -> tuple:
    from crowdtrack.scenes.crowd import WARMUP_DT, _Crowd, _preset, layout

    p = _preset(preset)
    lay = layout(preset, width=width, height=height, target_size=target_size)
    sim = _Crowd(p, lay, np.random.default_rng(seed), people)
    sim._populate()
    for _ in range(int(round(p.warmup_s / WARMUP_DT))):
        sim._frame(WARMUP_DT)
    pids, xs = [], []
    for f in range(frames):
        if f:
            sim._frame(1.0 / fps)
        pids.append(sim.people.pid.copy())
        xs.append((sim.people.x * sim.ppm).astype(np.float32))
        if progress is not None and f % 1000 == 0:
            progress("simulate", f, frames)
    sizes = np.concatenate(sim.sizes) if sim.sizes else np.zeros(0)
    return lay, pids, xs, sizes.astype(np.float64)


def write_long_scene(preset: str, out: str | Path, *, people: int, frames: int, width: int,
                     height: int, target_size: float, fps: float, seed: int = 0,
                     progress: Callable[[str, int, int], None] | None = None) -> dict:
    """Simulate and render ``frames`` frames of ``preset`` into the scene folder ``out``.

    Args:
        preset: a simulated preset (``crossing``, ``concourse``, ...).
        out: folder for ``video.mp4``, ``gt.csv``, ``seeds.csv``, ``births.csv`` (every
            person first seen after frame 0, at its first in-image frame) and
            ``scene.json``.
        people: people in the image at once (the simulator spawns to keep it).
        frames: frames to write.
        width, height: image size, px.
        target_size: mean shoulder width, px.
        fps: frames per second of the scene.
        seed: simulation and rendering seed.
        progress: called as ``progress(stage, done, total)`` now and then.

    Returns:
        The scene.json content (people ever in the image, per-frame count mean/max,
        fps, frames, ...) plus ``seconds`` of generation (wall clock).
    """
    from crowdtrack.scenes.motion import Motion
    from crowdtrack.scenes.render import Renderer
    from crowdtrack.scenes.scene import VIDEO_FOURCC

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lay, pids, xs, sizes = _simulate(preset, people, frames, width, height, target_size, fps,
                                     seed, progress)
    # columns in order of first appearance, as crowdtrack synth numbers them (ids 1..N)
    col_of = np.full(len(sizes), -1, np.int64)
    n = 0
    for pid in pids:
        new = pid[col_of[pid] < 0]
        col_of[new] = np.arange(n, n + new.size)
        n += new.size
    pid_of_col = np.empty(n, np.int64)
    pid_of_col[col_of[col_of >= 0]] = np.flatnonzero(col_of >= 0)
    size = sizes[pid_of_col]
    pos0 = np.full((1, n, 2), np.nan)
    pos0[0, col_of[pids[0]]] = xs[0]
    walls, obstacles = lay.walls_px(), lay.obstacles_px()
    r = Renderer(Motion(pos=pos0, ids=np.arange(1, n + 1), size=size,
                        group=np.full(n, -1, np.int64), fps=float(fps)),
                 width, height, seed=seed, walls=walls, obstacles=obstacles)
    per_person = {k: getattr(r, k) for k in ("_cloth", "_hair", "_bag", "_bag_col", "_phase",
                                             "_depth", "_head")}
    rng = np.random.default_rng([seed, 0x50A4])
    t = np.arange(frames) / fps
    gain = 1.0 + r.style.gain_amplitude * np.sin(2 * np.pi * t / r.style.gain_period_s
                                                 + rng.uniform(0, 2 * np.pi))
    start = rng.uniform([0, 0], [width, height])
    drift = rng.normal(0, 1, 2)
    drift *= 0.25 * max(width, height) / (np.linalg.norm(drift) + 1e-9) / 10.0
    cloud = start + drift * t[:, None]
    cloud = np.column_stack([bounce(cloud[:, 0], 0, width), bounce(cloud[:, 1], 0, height)])
    jitter = block_jitter(frames, r.style.jitter_px, rng)
    pre = max(1, int(fps // 2)) | 1  # the renderer smooths headings over ~0.5 s
    video, part = out / "video.mp4", out / "video.part.mp4"
    writer = cv2.VideoWriter(str(part), cv2.VideoWriter_fourcc(*VIDEO_FOURCC), float(fps),
                             (width, height))
    counts = np.zeros(frames, np.int64)
    gt_rows: list[tuple] = []
    seen_ids: set[int] = set()
    gt_path = out / "gt.csv"
    with gt_path.open("w", encoding="utf-8", newline="\n") as gt_fh:
        gt_fh.write("frame,id,x,y,w,h\n")
        try:
            for f0 in range(0, frames, CHUNK):
                f1 = min(frames, f0 + CHUNK)
                a = max(0, f0 - pre)
                cols = np.unique(np.concatenate([col_of[pids[f]] for f in range(a, f1)]))
                local = np.full(n, -1, np.int64)
                local[cols] = np.arange(cols.size)
                pos = np.full((f1 - a, cols.size, 2), np.nan)
                for f in range(a, f1):
                    pos[f - a, local[col_of[pids[f]]]] = xs[f]
                m = Motion(pos=pos, ids=cols + 1, size=size[cols],
                           group=np.full(cols.size, -1, np.int64), fps=float(fps))
                r.motion = m
                r._heading = Renderer._headings(m)
                for k, v in per_person.items():
                    setattr(r, k, v[cols])
                r._phase = per_person["_phase"][cols] + 2 * np.pi * 1.8 * a / fps
                r._gain, r._cloud, r.jitter = gain[a:f1], cloud[a:f1], jitter[a:f1]
                for f in range(f0, f1):
                    writer.write(r.render(f - a))
                    p = pos[f - a] + jitter[f]
                    inside = np.flatnonzero(np.isfinite(p[:, 0]) & (p[:, 0] >= 0)
                                            & (p[:, 0] < width) & (p[:, 1] >= 0)
                                            & (p[:, 1] < height))
                    counts[f] = inside.size
                    ids = cols[inside] + 1
                    order = np.argsort(ids)
                    rows = np.column_stack([np.full(inside.size, f), ids[order],
                                            p[inside][order], size[cols][inside][order],
                                            size[cols][inside][order]])
                    np.savetxt(gt_fh, rows, fmt="%d,%d,%.3f,%.3f,%.2f,%.2f")
                    for k in order:
                        i = int(ids[k])
                        if i not in seen_ids:
                            seen_ids.add(i)
                            gt_rows.append((f, i, *p[inside[k]], size[cols[inside[k]]]))
                if progress is not None:
                    progress("render", f1, frames)
        finally:
            writer.release()
    part.replace(video)
    first = [g for g in gt_rows if g[0] == 0]
    (out / "seeds.csv").write_text("id,x,y,w,h\n" + "".join(
        f"{i},{x:.3f},{y:.3f},{s:.2f},{s:.2f}\n" for _, i, x, y, s in first))
    (out / "births.csv").write_text("frame,id,x,y,w,h\n" + "".join(
        f"{f},{i},{x:.3f},{y:.3f},{s:.2f},{s:.2f}\n" for f, i, x, y, s in gt_rows if f > 0))
    summary = {
        "scene": preset, "kind": "simulated (long, chunked rendering)", "width": width,
        "height": height, "fps": float(fps), "frames": frames, "seed": seed,
        "video": video.name, "people": len(seen_ids), "seeded": len(first),
        "births": len(gt_rows) - len(first),
        "present_mean": round(float(counts.mean()), 1), "present_max": int(counts.max()),
        "target_size_px": round(float(np.median(size)), 2) if n else 0.0,
        "requested": {"people": people, "frames": frames, "target_size": target_size,
                      "fps": fps},
    }
    (out / "scene.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    summary["seconds"] = round(time.perf_counter() - t0, 1)
    return summary
