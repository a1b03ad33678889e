"""How crowdtrack's cost per target grows (``bench speed --scaling``).

Two series, crowdtrack only, on one scene (``crossing`` unless ``--scene`` names
another first), each point a generated scene with ``--people`` calibrated so the
seeded count comes close to the request (as for the main comparison):

- **fixed density**: 300, 600, 1,250, 2,500 and 5,000 seeded people at about
  480 people per megapixel (what ``crossing`` gives at 1,000 people on 1920x1080),
  the image growing with the count at 16:9, sides rounded to multiples of 16 px;
- **fixed count**: 1,000 seeded people on 1920x1080 (density d), on half that area
  (1360x768: 2d) and on a quarter (960x544: 4d), the last only if the scene fits
  that many people there (otherwise it is listed as skipped).

The cost is ``ms/target-frame`` of the tracking only (decoding timed separately
and subtracted, :func:`crowdtrack.bench.speed._run_crowdtrack`), with the ratio to
the series' first point. "Density" here is per megapixel of *image*: a scene's
walkable area need not grow with the image (``crossing`` is a corridor 14 m wide,
448 px at 16 px people, whatever the image height: at a fixed count per Mpx of image
its people per m² grow with the image's width), so every point also records
``walkable_per_m2``, seeded people per m² of walkable floor in the image.
"""

from __future__ import annotations

import math
from pathlib import Path

from crowdtrack.bench.table import format_table
from crowdtrack.errors import InputError

__all__ = ["DEFAULT", "QUICK", "count_sizes", "density_size", "run_scaling"]

#: Full series: fixed-density counts, density (people/Mpx), fixed count, its image,
#: the density factors of the fixed-count series (those after ``required`` may be skipped).
DEFAULT = {"people": (300, 600, 1250, 2500, 5000), "density": 480.0, "count": 1000,
           "size": (1920, 1080), "factors": (1, 2, 4), "required": 2}
#: ``--quick``: tiny versions for tests (density: 40 people on 640x360).
QUICK = {"people": (20, 40), "density": 40 / 0.2304, "count": 40, "size": (640, 360),
         "factors": (1, 2, 4), "required": 2}
_ROUND = 16  # px: image sides are multiples of this
_ASPECT = 16 / 9
_HEADERS = ["series", "size", "people/Mpx", "people/m² walkable", "targets", "frames",
            "ms/target-frame", "ratio to first", "frames/s", "e2e frames/s"]


def _round_side(v: float) -> int:
    """``v`` px to the nearest multiple of 16, halves up (at least 16)."""
    return max(_ROUND, _ROUND * math.floor(v / _ROUND + 0.5))


def density_size(people: int, density: float, aspect: float = _ASPECT) -> tuple[int, int]:
    """``(width, height)`` px of a ``aspect`` image holding ``people`` at ``density``
    people per megapixel, sides rounded to multiples of 16."""
    area = people / density * 1e6
    height = math.sqrt(area / aspect)
    return _round_side(height * aspect), _round_side(height)


def count_sizes(size: tuple[int, int], factors) -> list[tuple[int, int]]:
    """``size`` shrunk to ``1 / factor`` of its area for each factor (same aspect,
    sides rounded to multiples of 16; factor 1 keeps ``size`` as it is): the images
    that hold a fixed count at ``factor`` times the density."""
    return [tuple(size) if f == 1 else
            (_round_side(size[0] / math.sqrt(f)), _round_side(size[1] / math.sqrt(f)))
            for f in factors]


def _walkable_m2(scene: str, size: tuple[int, int], target_size: float) -> float | None:
    """Walkable floor inside the image, m², of ``scene`` at this size (None if unknown)."""
    from crowdtrack.scenes.crowd import layout

    lay = layout(scene, width=size[0], height=size[1], target_size=target_size)
    walkable = lay.regions.get("walkable")
    return None if walkable is None else walkable.area_in_image(lay.width_m, lay.height_m)


def _point(root: Path, scene: str, series: str, people: int, size: tuple[int, int],
           cfg: dict) -> dict:
    """Generate one scene and time crowdtrack on it; the JSON-ready point."""
    from crowdtrack.bench.speed import _run_crowdtrack, _scene

    d = root / f"scaling-{scene}-{series}-{people}-{size[0]}x{size[1]}"
    summary, used = _scene(d, people, cfg["frames"], size, cfg["target_size"], cfg["seed"],
                           scene)
    _, t = _run_crowdtrack(d / "video.mp4", d / "seeds.csv", cfg["frames"])
    walk = _walkable_m2(scene, size, cfg["target_size"])
    return {
        "series": series, "scene": scene, "width": size[0], "height": size[1],
        "people_requested": people, "people": used, "seeded": summary["seeded"],
        "targets": t["targets"], "frames": t["frames"],
        "density_per_mpx": summary["seeded"] / (size[0] * size[1] / 1e6),
        "walkable_m2": walk,
        "walkable_per_m2": None if not walk else summary["seeded"] / walk,
        "ms_per_target_frame": t["ms_per_target_frame"],
        "cpu_ms_per_target_frame": t["cpu_ms_per_target_frame"],
        "fps": t["fps"], "fps_end_to_end": t["fps_end_to_end"],
        "decode_seconds": t["decode_seconds"], "load_before": t["load_before"],
        "load_after": t["load_after"],
    }


def _with_ratios(points: list[dict]) -> list[dict]:
    """Add ``ratio``: each point's ms/target-frame over the series' first point's."""
    for p in points:
        p["ratio"] = p["ms_per_target_frame"] / points[0]["ms_per_target_frame"]
    return points


def _row(p: dict) -> list:
    return [p["series"], f"{p['width']}x{p['height']}", p["density_per_mpx"],
            "" if p["walkable_per_m2"] is None else p["walkable_per_m2"], p["targets"],
            p["frames"], p["ms_per_target_frame"], p["ratio"], p["fps"], p["fps_end_to_end"]]


def _plot(path: str, density: list[dict], count: list[dict], scene: str,
          per_mpx: float) -> None:
    """Two panels: cost per target-frame against people (fixed density) and against
    density (fixed count)."""
    from crowdtrack.bench.plot import Series, draw_line_plot, save_png, side_by_side

    size = (800, 560)
    p1 = draw_line_plot(
        [Series("fixed density", [p["targets"] for p in density],
                [p["ms_per_target_frame"] for p in density], markers=True)],
        title=f"{scene}: cost per target at ~{per_mpx:.0f} people/Mpx",
        xlabel="seeded people (image grows with them)", ylabel="ms per target-frame",
        xlog=True, size=size, legend="none")
    p2 = draw_line_plot(
        [Series(f"{count[0]['targets']} people", [p["density_per_mpx"] for p in count],
                [p["ms_per_target_frame"] for p in count], markers=True, colour=1)],
        title=f"{scene}: cost per target at a fixed count",
        xlabel="people per megapixel (image shrinks)", ylabel="ms per target-frame",
        size=size, legend="none")
    save_png(path, side_by_side([p1, p2]))


def run_scaling(cfg: dict, root: Path, plot: str | None = None) -> dict:
    """Measure both series (``cfg``: ``scene``, ``frames``, ``target_size``, ``seed``,
    ``quick``), print their table, draw ``plot`` (PNG) if given; the JSON dict."""
    s = QUICK if cfg["quick"] else DEFAULT
    scene = cfg["scene"]
    density = _with_ratios([_point(root, scene, "density", n, density_size(n, s["density"]),
                                   cfg) for n in s["people"]])
    count, skipped = [], []
    for i, (f, size) in enumerate(zip(s["factors"], count_sizes(s["size"], s["factors"]),
                                      strict=True)):
        try:
            p = _point(root, scene, "count", s["count"], size, cfg)
        except InputError as exc:
            if i < s["required"]:
                raise
            skipped.append({"series": "count", "density_factor": f, "width": size[0],
                            "height": size[1], "reason": str(exc)})
            continue
        count.append({**p, "density_factor": f})
    _with_ratios(count)
    print(format_table(_HEADERS, [_row(p) for p in density + count]))
    print(f"scaling ({scene}, crowdtrack only, {cfg['frames']} frames): ms/target-frame is "
          "tracking only (decoding excluded); ratio to the series' first point; people/Mpx "
          "= seeded people per megapixel of image.")
    for k in skipped:
        print(f"skipped: {k['series']} at {k['density_factor']}x density "
              f"({k['width']}x{k['height']}): {k['reason']}")
    if plot:
        _plot(plot, density, count, scene, s["density"])
        print(f"plot: {plot}")
    return {"scene": scene, "frames": cfg["frames"], "target_size": cfg["target_size"],
            "density_per_mpx": s["density"], "count": s["count"],
            "fixed_density": density, "fixed_count": count, "skipped": skipped, "plot": plot}
