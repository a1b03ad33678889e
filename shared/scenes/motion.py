"""People's motion through a scene: the hand-off between motion sources and the renderer."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Motion"]


@dataclass(frozen=True)
class Motion:
    """Positions of every person of a scene in every frame.

    Produced by the crowd simulator (:mod:`crowdtrack.scenes.crowd`) and by the
    real-trajectory loaders (:mod:`crowdtrack.scenes.realdata`); consumed by the
    renderer (:mod:`crowdtrack.scenes.render`).

    Attributes:
        pos: ``(F, N, 2)`` float64 centre of each person's head/shoulders seen
            from above, image pixels (x right, y down); NaN in frames where the
            person is not in the scene (not yet entered, or gone). Positions may
            lie outside the image (people walking in or out).
        ids: ``(N,)`` int64 person ids, unique, in column order of ``pos``.
        size: ``(N,)`` float64 body size in pixels (shoulder width; the box is
            ``size x size``).
        group: ``(N,)`` int64 group label, -1 for people walking alone; people
            with the same label walk together.
        fps: frames per second of the scene.
    """

    pos: np.ndarray
    ids: np.ndarray
    size: np.ndarray
    group: np.ndarray
    fps: float

    def __post_init__(self) -> None:
        f, n, two = self.pos.shape
        if two != 2 or self.ids.shape != (n,) or self.size.shape != (n,):
            raise ValueError(
                f"Motion: pos {self.pos.shape}, ids {self.ids.shape}, size {self.size.shape} "
                "do not agree; expected pos (F, N, 2), ids (N,), size (N,)"
            )
        if self.group.shape != (n,):
            raise ValueError(f"Motion: group {self.group.shape} should be ({n},)")

    @property
    def frames(self) -> int:
        """Number of frames F."""
        return int(self.pos.shape[0])

    @property
    def people(self) -> int:
        """Number of people N over the whole scene."""
        return int(self.pos.shape[1])

    def velocity(self) -> np.ndarray:
        """``(F, N, 2)`` float64 velocity in pixels per frame (central differences; NaN
        where the person is absent; one-sided at the ends of a presence)."""
        v = np.full_like(self.pos, np.nan)
        if self.frames < 2:
            return np.zeros_like(self.pos)
        fwd = self.pos[1:] - self.pos[:-1]
        v[1:-1] = 0.5 * (fwd[1:] + fwd[:-1])
        v[0] = fwd[0]
        v[-1] = fwd[-1]
        # one-sided where a neighbour frame is missing
        miss = np.isnan(v[..., 0])
        v[:-1][miss[:-1]] = fwd[miss[:-1]]
        miss = np.isnan(v[..., 0])
        v[1:][miss[1:]] = fwd[miss[1:]]
        return v
