"""Human-readable tables of an :class:`~crowdtrack.eval.metrics.EvalResult`."""

from __future__ import annotations

import math

from crowdtrack.eval.accuracy import LOST_MIN_FRAMES, LOST_MIN_PERCENT
from crowdtrack.eval.metrics import EvalResult

__all__ = ["format_per_target", "format_summary"]


def _share(v: float) -> str:
    return "   n/a" if v is None or not math.isfinite(v) else f"{v:.4f}"


def _px(v: float) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.2f} px"


def format_summary(r: EvalResult, *, gt_name: str = "", tracks_name: str = "") -> str:
    """The summary table ``crowdtrack eval`` prints, as one string (no trailing newline)."""
    seeded = "ids at frame 0 of the ground truth"
    if r.seeded_from == "seeds":
        seeded = "ids of the seeds file"
    c, i, h = r.clear, r.identity, r.hota
    lines = [
        f"ground truth  {r.gt_points:>10,} points {r.gt_ids:>7,} ids    "
        f"frames {r.first_frame}..{r.last_frame}  {gt_name}".rstrip(),
        f"tracks        {r.track_points:>10,} points {r.track_ids:>7,} ids    "
        f"{tracks_name}".rstrip(),
        f"seeded        {r.seeded_points:>10,} points {r.seeded_targets:>7,} targets ({seeded})",
    ]
    if r.seeds_without_gt:
        lines.append(f"              {r.seeds_without_gt:,} seeded ids have no ground-truth "
                     "rows and are not scored")
    lines += ["", "Accuracy: same id, seeded targets, every frame they are in the image"]
    for t, v in r.accuracy.items():
        lines.append(f"  acc@{t:<4g}  {_share(v)}")
    if r.threshold not in r.accuracy:
        lines.append(f"  acc@{r.threshold:<4g}  {_share(r.acc_at_threshold)}")
    lines += [
        f"  same-id error  mean {_px(r.mean_error_px)}, median {_px(r.median_error_px)} "
        "(points that have a track point)",
        f"  lost for good  {_share(r.lost_share)}  ({r.lost_count:,} of {r.seeded_targets:,} "
        f"targets: final run of misses at {r.threshold:g} px",
        f"                 >= max({LOST_MIN_FRAMES} frames, {LOST_MIN_PERCENT}% of presence), "
        "or all of it)",
        "",
        f"MOT metrics: all ids, a match is d <= {r.threshold:g} px "
        f"(HOTA: d <= 2T(1-alpha), alpha 0.05..0.95)",
        f"  MOTA  {_share(c.mota)}   MODA  {_share(c.moda)}   MOTP  {_px(c.motp_px)}"
        f"   recall {_share(c.recall)}   precision {_share(c.precision)}",
        f"  IDF1  {_share(i.idf1)}   IDP   {_share(i.idp)}   IDR   {_share(i.idr)}",
        f"  HOTA  {_share(h.hota)}   DetA  {_share(h.deta)}   AssA  {_share(h.assa)}"
        f"   LocA  {_share(h.loca)}",
        f"  TP {c.tp:,}   FN {c.fn:,}   FP {c.fp:,}   IDSW {c.idsw:,}   Frag {c.frag:,}"
        f"   MT {c.mt:,}   PT {c.pt:,}   ML {c.ml:,}",
    ]
    return "\n".join(lines)


def format_per_target(r: EvalResult) -> str:
    """One line per seeded target: id, frames present, hits, acc@T, first/last frame,
    first missed frame, start of the final lost run, lost-for-good flag."""
    t = r.targets
    acc_col = f"acc@{r.threshold:g}"
    head = (
        f"{'id':>8} {'frames':>7} {'hits':>7} {acc_col:>8} {'first':>6} {'last':>6} "
        f"{'1st_miss':>8} {'lost_from':>9} lost"
    )
    lines = [head]
    for row in t.rows():
        fm = "-" if row["first_miss"] is None else str(row["first_miss"])
        lf = "-" if row["lost_from"] is None else str(row["lost_from"])
        lines.append(
            f"{row['id']:>8} {row['frames']:>7} {row['hits']:>7} {row['acc']:>8.4f} "
            f"{row['first_frame']:>6} {row['last_frame']:>6} {fm:>8} {lf:>9} "
            f"{'yes' if row['lost_for_good'] else 'no'}"
        )
    return "\n".join(lines)
