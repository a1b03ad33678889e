"""Tracks drawn over video frames (:class:`Annotator`, ``crowdtrack draw``): each
person's point, id and trail in their id's colour, tentative and lost people marked, the
ground truth in a panel beside, a density heatmap."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["Annotator"]

# BGR
_TENTATIVE = (0, 215, 255)
_LOST = (150, 150, 150)
_GT = (60, 200, 60)
_PALETTE = ((230, 159, 0), (86, 180, 233), (0, 158, 115), (240, 228, 66), (0, 114, 178),
            (213, 94, 0), (204, 121, 167), (255, 255, 255))


class Annotator:
    """Draws one frame at a time (:meth:`frame`) from a tracks table.

    Args:
        tracks: :class:`~crowdtrack.io.tables.Tracks`.
        gt: :class:`~crowdtrack.io.tables.GroundTruth` for the panel beside, or None.
        trail: frames of trail behind each person.
        ids_up_to: ids are written when a frame has at most this many people.
        heatmap: lay the density of people over the image.
        size: a typical person's size, px (the dots' and the heatmap's scale).
    """

    def __init__(self, tracks, gt=None, *, trail: int = 12, ids_up_to: int = 400,
                 heatmap: bool = False, size: float = 12.0) -> None:
        self.trail, self.ids_up_to, self.heatmap = int(trail), int(ids_up_to), heatmap
        self.size = float(size)
        self.t = self._index(tracks.frame, tracks.ids, tracks.xy,
                             tracks.state if tracks.state is not None
                             else np.full(len(tracks.frame), "active"))
        self.g = (self._index(gt.frame, gt.ids, gt.xy, np.full(len(gt.frame), "active"))
                  if gt is not None else None)

    def _index(self, frame, ids, xy, state) -> dict:
        order = np.lexsort((ids, frame))
        f = frame[order]
        last = int(f.max()) if len(f) else -1
        return {"frame": f, "ids": ids[order], "xy": xy[order], "state": state[order],
                "bounds": np.searchsorted(f, np.arange(last + 2)), "last": last}

    @property
    def frames(self) -> int:
        """Frames the tracks cover (0 to their last)."""
        return self.t["last"] + 1

    def frame(self, img, f: int):
        """Frame ``f`` (``img``, ``(H, W, 3)`` uint8 BGR) annotated; ``(H, 2W, 3)`` with
        the ground-truth panel."""
        out = img.copy()
        if self.heatmap:
            self._heat(out, self._rows(self.t, f, 0))
        n = self._people(out, self.t, f, tracks=True)
        self._corner(out, f, "tracks", n)
        if self.g is None:
            return out
        right = img.copy()
        n = self._people(right, self.g, f, tracks=False)
        self._corner(right, f, "ground truth", n)
        cv2.line(right, (0, 0), (0, right.shape[0] - 1), (255, 255, 255), 2)
        return np.concatenate([out, right], axis=1)

    # ---------------------------------------------------------------- pieces

    def _rows(self, ix, f: int, back: int):
        """Row indices of frames ``f - back`` .. ``f``."""
        b = ix["bounds"]
        if f > ix["last"] or f < 0:
            return np.zeros(0, np.int64)
        lo = max(f - back, 0)
        return np.arange(b[lo], b[f + 1])

    def _people(self, img, ix, f: int, tracks: bool) -> int:
        """Frame ``f``'s live people of ``ix`` drawn on ``img``; how many."""
        now = self._rows(ix, f, 0)
        now = now[ix["state"][now] != "ended"]
        ids, xy, state = ix["ids"][now], ix["xy"][now], ix["state"][now]
        colour = np.asarray(_PALETTE)[ids % len(_PALETTE)] if tracks else np.tile(_GT,
                                                                                   (len(ids), 1))
        # trails: the last frames of the people live now, one polyline each, by colour
        back = self._rows(ix, f, self.trail)
        back = back[np.isin(ix["ids"][back], ids)]
        if len(back):
            order = np.lexsort((ix["frame"][back], ix["ids"][back]))
            back = back[order]
            bid = ix["ids"][back]
            cut = np.flatnonzero(np.diff(bid)) + 1
            pts = np.split(np.rint(ix["xy"][back]).astype(np.int32), cut)
            heads = np.concatenate([[0], cut])
            col = (np.asarray(_PALETTE)[bid[heads] % len(_PALETTE)] if tracks
                   else np.tile(_GT, (len(heads), 1)))
            for c in np.unique(col, axis=0):  # one call per colour, every person at once
                same = np.flatnonzero((col == c).all(axis=1))
                cv2.polylines(img, [pts[k] for k in same], False, tuple(int(v) for v in c), 1,
                              cv2.LINE_AA)
        r = max(2, int(round(self.size / 4)))
        ten, lost = state == "tentative", state == "lost"
        sure = ~ten & ~lost
        self._dots(img, xy[sure], colour[sure], r, "disk")
        self._dots(img, xy[ten], np.tile(_TENTATIVE, (int(ten.sum()), 1)), r + 1, "ring")
        self._dots(img, xy[lost], np.tile(_LOST, (int(lost.sum()), 1)), r + 1, "cross")
        if 0 < len(ids) <= self.ids_up_to:
            scale = max(0.3, self.size / 40)
            for i, (x, y) in zip(ids.tolist(), np.rint(xy).astype(int).tolist(), strict=True):
                cv2.putText(img, str(i), (x + r + 1, y - r - 1), cv2.FONT_HERSHEY_SIMPLEX,
                            scale, (255, 255, 255), 1, cv2.LINE_AA)
        return len(ids)

    def _dots(self, img, xy, colour, r: int, kind: str) -> None:
        """Disks, rings or crosses (``kind``) of radius ``r`` at ``xy`` ``(N, 2)`` in
        ``colour`` ``(N, 3)``, every one at once by index arithmetic."""
        if not len(xy):
            return
        h, w = img.shape[:2]
        dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
        d2 = dx * dx + dy * dy
        m = {"disk": d2 <= r * r, "ring": (d2 <= r * r) & (d2 >= (r - 1.5) ** 2),
             "cross": (np.abs(dx) == np.abs(dy)) & (d2 <= r * r)}[kind]
        c = np.rint(xy).astype(np.int64)
        oy, ox = dy[m], dx[m]
        ys = (c[:, 1, None] + oy[None]).ravel()
        xs = (c[:, 0, None] + ox[None]).ravel()
        col = np.repeat(np.asarray(colour, np.uint8), len(oy), axis=0)
        ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
        img[ys[ok], xs[ok]] = col[ok]

    def _heat(self, img, rows) -> None:
        """The density of the people of ``rows`` over ``img``: a histogram on a grid of
        a quarter size, blurred over two sizes, coloured and blended where it is
        non-zero."""
        if not len(rows):
            return
        h, w = img.shape[:2]
        cell = max(1.0, self.size / 4)
        gh, gw = int(np.ceil(h / cell)), int(np.ceil(w / cell))
        xy = self.t["xy"][rows]
        gx = np.clip((xy[:, 0] / cell).astype(int), 0, gw - 1)
        gy = np.clip((xy[:, 1] / cell).astype(int), 0, gh - 1)
        grid = np.zeros((gh, gw), np.float32)
        np.add.at(grid, (gy, gx), 1.0)
        sigma = 2 * self.size / cell
        grid = cv2.GaussianBlur(grid, (0, 0), sigma)
        peak = float(grid.max())
        if peak <= 0:
            return
        level = cv2.resize(grid / peak, (w, h), interpolation=cv2.INTER_LINEAR)
        colour = cv2.applyColorMap((level * 255).astype(np.uint8), cv2.COLORMAP_JET)
        a = (np.clip(level * 1.5, 0, 1) * 0.55 * (level > 0.05))[..., None]  # none where empty
        img[:] = (img * (1 - a) + colour * a).astype(np.uint8)

    def _corner(self, img, f: int, title: str, n: int) -> None:
        scale = max(0.45, img.shape[0] / 1400)
        lines = [f"{title}  frame {f}  {n} people"]
        if title == "tracks":
            lines.append("tentative: yellow ring   lost: grey cross")
        if title == "tracks" and self.heatmap:
            lines.append("heatmap: density of people, blue low, red high")
        y = int(24 * scale / 0.6)
        for text in lines:
            cv2.putText(img, text, (10, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3,
                        cv2.LINE_AA)
            cv2.putText(img, text, (10, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255),
                        1, cv2.LINE_AA)
            y += int(22 * scale / 0.6)
