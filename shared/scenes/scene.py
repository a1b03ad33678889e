"""Scene directories: a rendered video with its ground truth and seeds.

A scene directory holds ``video.mp4`` (or ``video.avi``), ``gt.csv``
(``frame,id,x,y,w,h``: every person in every frame their centre is inside the
image, people entering later included), ``seeds.csv`` (``id,x,y,w,h``: the
people visible in frame 0) and ``scene.json`` (what generated it, and its
measured size: people, density, frames, generation time).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from crowdtrack.errors import InputError
from crowdtrack.io.tables import GroundTruth, Seeds, write_ground_truth, write_seeds
from crowdtrack.scenes.motion import Motion
from crowdtrack.scenes.render import Renderer, RenderStyle

__all__ = ["SceneFiles", "find_scene", "write_scene"]

VIDEO_FOURCC = "mp4v"  # MPEG-4 Part 2: lossy, in every OpenCV wheel, byte-deterministic


@dataclass(frozen=True)
class SceneFiles:
    """Paths of a scene directory's files."""

    video: Path
    gt: Path
    seeds: Path
    meta: Path


def find_scene(directory: str | Path) -> SceneFiles:
    """The files of an existing scene directory, or :class:`InputError` naming what is missing."""
    d = Path(directory)
    if not d.is_dir():
        raise InputError(f"{d}: not a scene directory (make one with `crowdtrack synth`)")
    videos = sorted(p for p in d.glob("video.*") if p.suffix in (".mp4", ".avi"))
    missing = [n for n in ("gt.csv", "seeds.csv") if not (d / n).is_file()]
    if not videos:
        missing.insert(0, "video.mp4|video.avi")
    if missing:
        raise InputError(f"{d}: scene directory lacks {', '.join(missing)}")
    return SceneFiles(videos[0], d / "gt.csv", d / "seeds.csv", d / "scene.json")


def write_scene(
    motion: Motion,
    out: str | Path,
    *,
    width: int,
    height: int,
    seed: int,
    meta: dict,
    background: np.ndarray | None = None,
    style: RenderStyle | None = None,
    progress: Callable[[int, int], None] | None = None,
    walls: list[np.ndarray] | None = None,
    obstacles: np.ndarray | None = None,
    renderer: Renderer | None = None,
    codec: str = VIDEO_FOURCC,
    bitrate: int = 0,
) -> dict:
    """Render ``motion`` and write a scene directory at ``out``.

    Args:
        motion: people's positions; the renderer's camera jitter is added to them
            for the ground truth, so GT points are where people appear.
        out: directory to create or overwrite files in.
        width, height: video size, pixels.
        seed: the scene seed (rendering randomness).
        meta: what generated the scene (scene name, parameters); stored in scene.json.
        background: a real ``(height, width, 3)`` BGR background, or None.
        style: rendering difficulty; None for the standard one.
        progress: called as ``progress(done, total)`` after each frame.
        walls, obstacles: the scene's structures in pixels, drawn on a procedural floor.
        renderer: draws the frames and says where the ground truth is
            (:meth:`Renderer.truth`); None: a :class:`Renderer` of ``motion``.
        codec: ``"mp4v"`` (OpenCV's MPEG-4 Part 2 at its default rate), or ``"mpeg4"``
            / ``"h264"`` at ``bitrate`` bits/s (PyAV).

    Returns:
        The scene.json content: ``meta`` plus measured ``people`` (ids ever in the
        image), ``seeded``, ``present_mean``/``present_max`` (people in a frame),
        ``density_per_mpx`` (people per megapixel, mean), ``frames``,
        ``lookalike_share`` (people at frame 0 with a look-alike, same clothing and
        hair palette entry, within three body sizes), ``codec_psnr_db`` (frame 0
        after the lossy codec against the rendered frame); and ``seconds``
        taken (not stored, so the files stay byte-identical for a seed).
    """
    t0 = time.perf_counter()
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the scene directory ({exc.strerror})") from None
    if renderer is None:
        renderer = Renderer(motion, width, height, seed=seed, background=background,
                            style=style, walls=walls, obstacles=obstacles)
    video = out / "video.mp4"
    part = out / "video.part.mp4"
    writer = _VideoWriter(part, codec, motion.fps, (width, height), bitrate)
    frames, ids, xy, wh = [], [], [], []
    try:
        for f in range(motion.frames):
            writer.write(renderer.render(f))
            p, size = renderer.truth(f)
            inside = np.flatnonzero(
                np.isfinite(p[:, 0]) & (p[:, 0] >= 0) & (p[:, 0] < width)
                & (p[:, 1] >= 0) & (p[:, 1] < height)
            )
            frames.append(np.full(inside.size, f, np.int64))
            ids.append(motion.ids[inside])
            xy.append(p[inside])
            wh.append(np.repeat(size[inside, None], 2, axis=1))
            if progress is not None:
                progress(f + 1, motion.frames)
    finally:
        writer.release()
    part.replace(video)
    gt = GroundTruth(
        frame=np.concatenate(frames), ids=np.concatenate(ids),
        xy=np.concatenate(xy).reshape(-1, 2), wh=np.concatenate(wh).reshape(-1, 2),
    )
    first = gt.frame == 0
    seeds = Seeds(ids=gt.ids[first], xy=gt.xy[first], wh=gt.wh[first])
    write_ground_truth(out / "gt.csv", gt)
    write_seeds(out / "seeds.csv", seeds)
    counts = np.bincount(gt.frame, minlength=motion.frames)
    lookalike = _lookalike_share(motion, renderer.appearance_class)
    psnr = _codec_psnr(video, renderer.render(0))
    summary = dict(meta)
    summary.update(
        width=width,
        height=height,
        fps=motion.fps,
        frames=motion.frames,
        seed=seed,
        video=video.name,
        people=int(np.unique(gt.ids).size),
        seeded=len(seeds),
        present_mean=round(float(counts.mean()), 1),
        present_max=int(counts.max()) if counts.size else 0,
        density_per_mpx=round(float(counts.mean()) / (width * height / 1e6), 1),
        target_size_px=round(float(np.median(motion.size)), 2) if motion.people else 0.0,
        lookalike_share=round(lookalike, 3),
        codec_psnr_db=round(psnr, 1),
    )
    # scene.json stays byte-identical for a seed: the timing is returned, not stored
    (out / "scene.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    summary["seconds"] = round(time.perf_counter() - t0, 2)
    return summary


class _VideoWriter:
    """``video.part.mp4`` in one of the codecs :func:`write_scene` offers."""

    def __init__(self, path: Path, codec: str, fps: float, size: tuple[int, int],
                 bitrate: int) -> None:
        self.path, self.codec = path, codec
        if codec == VIDEO_FOURCC:
            self._cv = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), fps, size)
            if not self._cv.isOpened():
                raise InputError(f"{path}: OpenCV cannot open a {codec} video writer here")
            return
        if codec not in ("mpeg4", "h264"):
            raise InputError(f"codec {codec!r}: choose mp4v, mpeg4 or h264")
        try:
            import av
        except ImportError:
            raise InputError("H.264 and rate-controlled MPEG-4 scenes need PyAV: pip install "
                             "-e '.[scenes]'") from None
        from fractions import Fraction

        self._cv = None
        self._out = av.open(str(path), "w")
        rate = Fraction(fps).limit_denominator(1001)
        self._stream = self._out.add_stream("libx264" if codec == "h264" else "mpeg4",
                                            rate=rate)
        self._stream.width, self._stream.height = size
        self._stream.pix_fmt = "yuv420p"
        self._stream.bit_rate = int(bitrate) or 3_000_000
        # one thread, fixed settings: the same frames give the same bytes
        self._stream.thread_count = 1
        if codec == "h264":  # a camera's encoder: no B-frames, a key frame every 2 s
            self._stream.options = {"bframes": "0", "g": str(max(1, round(2 * fps))),
                                    "preset": "veryfast", "threads": "1"}
        self._frame_type = av.VideoFrame

    def write(self, img: np.ndarray) -> None:
        if self._cv is not None:
            self._cv.write(img)
            return
        for packet in self._stream.encode(self._frame_type.from_ndarray(img, format="bgr24")):
            self._out.mux(packet)

    def release(self) -> None:
        if self._cv is not None:
            self._cv.release()
            return
        for packet in self._stream.encode():
            self._out.mux(packet)
        self._out.close()


def _lookalike_share(motion: Motion, appearance: np.ndarray) -> float:
    """Share of people present at frame 0 with a same-class person within 3 body sizes."""
    present = np.flatnonzero(np.isfinite(motion.pos[0, :, 0])) if motion.frames else []
    if len(present) < 2:
        return 0.0
    pts = motion.pos[0, present]
    pairs = cKDTree(pts).query_pairs(3.0 * float(np.median(motion.size)), output_type="ndarray")
    same = pairs[appearance[present[pairs[:, 0]]] == appearance[present[pairs[:, 1]]]]
    has = np.zeros(len(present), bool)
    has[same.ravel()] = True
    return float(has.mean())


def _codec_psnr(video: Path, rendered: np.ndarray) -> float:
    """PSNR (dB) of the video's first decoded frame against what was rendered."""
    cap = cv2.VideoCapture(str(video))
    ok, decoded = cap.read()
    cap.release()
    if not ok:
        raise InputError(f"{video}: the video just written cannot be decoded")
    mse = float(np.mean((decoded.astype(np.float64) - rendered.astype(np.float64)) ** 2))
    return 99.0 if mse == 0 else 10.0 * np.log10(255.0**2 / mse)
