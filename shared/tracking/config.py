"""The tracker's configuration: one pydantic model per concern, loadable from TOML.

Every field has a description, a unit and bounds; unknown keys are errors
(``extra="forbid"``). Sizes given "in target sizes" are multiples of the
median seed box size, so one configuration serves 8 px and 30 px targets.
``crowdtrack track --print-config`` prints the defaults as TOML.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from crowdtrack.cores import available_cores
from crowdtrack.errors import InputError
from crowdtrack.io.configfile import load_model
from crowdtrack.tracking.names import NO_DETECT_HELP, TERMS

__all__ = [
    "TERMS",
    "AppearanceConfig",
    "CandidateConfig",
    "ComputeConfig",
    "DetectorConfig",
    "GroupConfig",
    "LifecycleConfig",
    "MotionConfig",
    "NeighbourhoodConfig",
    "PipelineConfig",
    "ProximityConfig",
    "SolverConfig",
    "NO_DETECT_HELP",
    "TrackerConfig",
    "load_config",
]



class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AppearanceConfig(_Model):
    """Appearance term c_a: a per-target correlation filter's response, negated."""

    model: Literal["kcf", "ncc"] = Field(
        "kcf", description="kcf: kernelised correlation filter on colour features; ncc: "
        "normalised cross-correlation template (the baseline)")
    padding: float = Field(1.0, ge=0.5, le=4.0, description="context around the target in "
                           "the filter window, in target sizes (window = (1 + padding) x size; "
                           "in a dense crowd more context is mostly neighbours: 1.0 measured "
                           "more accurate than 1.5 on every dense scene and 20% faster; 0.5 is "
                           "1.8x cheaper again and more accurate on generated crowds, but loses "
                           "the real PETS 2009 walkers: docs/SPEED.md)")
    sigma: float = Field(0.2, gt=0.0, le=2.0, description="KCF Gaussian kernel width, in units "
                         "of the features' root-mean-square difference per element (Henriques "
                         "et al. use 0.2 on raw pixels; narrower kernels give real video's "
                         "changing appearance peaks too low to follow or to learn from)")
    learning_rate: float = Field(0.03, ge=0.0, le=1.0, description="model update rate per "
                                 "frame (0 = never update)")
    min_update_score: float = Field(0.35, ge=-1.0, le=1.0, description="no model update when "
                                    "the response at the chosen location is below this")
    crowded_distance: float = Field(0.6, ge=0.0, le=3.0, description="no model update when "
                                    "another target is closer than this, in target sizes")
    anchor: Annotated[float, Field(ge=-2.0, le=2.0)] | Literal["auto"] = Field(
        "auto", description="the filter window's centre lies this many target sizes below "
        "the tracked point (image down): 0 for a camera looking down on heads; about 0.3 for "
        "a camera at a slant whose tracked point is the head, so the window holds the "
        "person's own head and shoulders more than the people behind; 'auto': 0.3 when the "
        "seeds' sizes grow down the image (a slant) and their boxes are not tall (bodies), "
        "else 0 (crowdtrack.tracking.camera; docs/TRACKER.md)")
    scale: bool = Field(False, description="cut each target's filter window at its own size "
                        "(its box over the stream's size, in quarter octaves, 1/3..3x), so "
                        "near and far people under perspective fill their windows alike; off: "
                        "every window at the stream's size in image pixels")
    static_after: int = Field(25, ge=0, le=100_000, description="frames: a candidate spot "
                              "whose box (the target's size) is mostly (over half its pixels) "
                              "unchanged for longer than this is background that does not move "
                              "(an occluder in front of the person, a pillar's edge, a street "
                              "sign, a figure in a still photograph); for a target that moved "
                              "over its recent history it is no evidence: it scores 0, and a "
                              "target that picks it goes to its prediction (coasts) and learns "
                              "nothing there (crowdtrack.tracking.occlusion; 0: off)")
    static_speed: float = Field(0.3, gt=0.0, le=10.0, description="target sizes per frame: "
                                "only targets slower than this coast on static background; a "
                                "faster one's prediction runs away from it (people walking at "
                                "7 frames/s move half their head's size a frame)")
    static_change: float = Field(12.0, gt=0.0, le=255.0, description="grey levels: a pixel "
                                 "that stays within this of the value it had when it last "
                                 "changed is unchanged (codec noise is less, a person passing "
                                 "more)")


class CandidateConfig(_Model):
    """Where each target may go in a frame."""

    radius: float = Field(1.0, gt=0.0, le=3.0, description="half-width of the square search "
                          "region around the prediction, in target sizes (SPEC: region ~2x size)")
    stride: int = Field(2, ge=1, le=8, description="spacing of the dense candidate grid, px")
    speedup: bool = Field(True, description="keep only the top extrema of the linear-term map "
                          "and samples around them (the paper's speed-up) instead of the grid")
    extrema: int = Field(3, ge=1, le=10, description="speed-up: extrema kept per target (m)")
    samples_step: int = Field(2, ge=1, le=4, description="speed-up: spacing of the 3x3 samples "
                              "around each extremum, px (2 covers a 6x6 neighbourhood)")
    subpixel: bool = Field(True, description="refine the chosen location to sub-pixel by a "
                           "parabola through the appearance response")


class MotionConfig(_Model):
    """Motion term c_m: constant-velocity prediction, Gaussian cost of distance."""

    enabled: bool = Field(True, description="use the motion term")
    weight: float = Field(0.3, ge=0.0, le=10.0, description="zeta, weight of c_m")
    sigma: float = Field(0.5, gt=0.0, le=5.0, description="cost scale, in target sizes")
    smoothing: float = Field(0.5, gt=0.0, le=1.0, description="weight of the newest "
                             "displacement in the velocity estimate (exponential average)")
    coast: float = Field(0.0, ge=0.0, le=1.0, description="factor on smoothing for a "
                         "low-confidence frame: a move without appearance evidence teaches the "
                         "velocity less (0 = keep the velocity)")
    flow: Literal["off", "first", "always"] = Field(
        "first", description="predict each target's move by optical flow at its position "
        "(pyramidal Lucas-Kanade, forward-backward checked): 'always' centres the search "
        "window and the motion term on it wherever the check passes, 'first' only while the "
        "velocity is unknown (a seed's or birth's first move), 'off' uses constant velocity "
        "alone (the paper's motion term)")
    flow_check: float = Field(1.0, gt=0.0, le=20.0, description="forward-backward check, "
                              "px: a flow move whose backward flow lands farther than this "
                              "from its start is not used")
    hold: bool = Field(False, description="a target whose chosen location has a "
                       "low-confidence response (below lifecycle.min_score) moves to its "
                       "prediction instead: with no appearance evidence it coasts rather "
                       "than slide along an occluder's edge (helps behind pillars, costs PETS "
                       "heads and a slant scene: off by default, docs/TRACKER.md)")
    hold_after: int = Field(0, ge=0, le=1000, description="hold only targets already "
                            "low-confident for this many frames before (a one-frame dip moves "
                            "as the joint solve says)")
    hold_psr: float = Field(4.0, ge=0.0, le=1000.0, description="hold only targets whose "
                            "response has no clear peak: peak-to-sidelobe ratio (peak minus "
                            "mean, over the standard deviation, of the response window) "
                            "below this, as when hidden; a track that drifted beside its "
                            "person still has a peak and follows it (1000: every "
                            "low-confidence target)")


class NeighbourhoodConfig(_Model):
    """Neighbourhood-motion term c_nm: predicted by coherent neighbours' velocities."""

    enabled: bool = Field(True, description="use the neighbourhood-motion term")
    weight: float = Field(0.2, ge=0.0, le=10.0, description="eta, weight of c_nm")
    sigma: float = Field(0.5, gt=0.0, le=5.0, description="cost scale, in target sizes")
    history: int = Field(10, ge=2, le=100, description="frames of track history for coherence")
    radius: float = Field(3.0, gt=0.0, le=20.0, description="neighbours within this distance, "
                          "in target sizes")
    max_neighbours: int = Field(5, ge=1, le=20, description="at most this many neighbours")
    min_correlation: float = Field(0.5, ge=-1.0, le=1.0, description="velocity correlation "
                                   "needed for a neighbour to count as coherent")
    scale: float = Field(1.0, gt=0.0, le=20.0, description="s of w_j = exp(-d_j/s)/sum, in "
                         "target sizes")


class ProximityConfig(_Model):
    """Spatial-proximity term P: penalty on candidates of different targets close together."""

    enabled: bool = Field(True, description="use the proximity term")
    weight: float = Field(1.0, ge=0.0, le=10.0, description="weight of P")
    sigma: float = Field(0.5, gt=0.0, le=5.0, description="sigma of exp(-d^2/2 sigma^2), in "
                         "target sizes (SPEC: half the target size)")
    cutoff: float = Field(2.5, gt=0.0, le=5.0, description="pairs farther than this many "
                          "sigmas are left out (exp(-3.1) = 0.04 at 2.5)")
    keep_close: float = Field(3.0, ge=0.0, le=100.0, description="a pair of targets already "
                              "d px apart gets sigma at most d / keep_close: people who are "
                              "close (overlapping in the image) are not pushed apart, only "
                              "kept from collapsing onto one spot (0: one sigma for all)")


class GroupConfig(_Model):
    """Group-formation term G: reward on keeping group minimum-spanning-tree edge lengths."""

    enabled: bool = Field(True, description="use the group term")
    weight: float = Field(0.5, ge=0.0, le=10.0, description="weight of G")
    sigma: float = Field(0.5, gt=0.0, le=5.0, description="sigma of the edge-length deviation, "
                         "in target sizes")
    rebuild_every: int = Field(10, ge=1, le=1000, description="tau, frames between rebuilds of "
                               "the groups and their trees")
    radius: float = Field(2.5, gt=0.0, le=20.0, description="group members are within this "
                          "distance of each other, in target sizes")
    min_correlation: float = Field(0.8, ge=-1.0, le=1.0, description="velocity correlation over "
                                   "the history needed to join a group")


class SolverConfig(_Model):
    """The per-frame BQP solve (crowdtrack.bqp.solve_bqp)."""

    method: Literal["swap", "away", "fw"] = Field("swap", description="Frank-Wolfe variant")
    eps: float = Field(1e-2, gt=0.0, le=10.0, description="duality-gap stop")
    max_iter: int = Field(100, ge=0, le=100000, description="iteration cap per frame")
    convexify: bool = Field(False, description="solve the convexified relaxation")
    kicks: int = Field(0, ge=0, le=1000, description="rounds of iterated local search "
                       "after rounding (solve_bqp's kicks); each costs about one local search")


class LifecycleConfig(_Model):
    """When targets end or are marked lost."""

    min_score: float = Field(0.2, ge=-1.0, le=1.0, description="a frame whose appearance "
                             "response at the chosen location is below this is low-confidence")
    lost_after: int = Field(10, ge=1, le=10000, description="consecutive low-confidence frames "
                            "after which a target is marked lost (it is still tracked, and "
                            "active again when its appearance model finds it)")
    dead_after: int = Field(100, ge=1, le=1000000, description="consecutive low-confidence "
                            "frames after which a lost target ends (dead): the window in which "
                            "it can be re-acquired")
    exit_margin: float = Field(0.0, ge=-100.0, le=100.0, description="a target whose centre "
                               "is this many px beyond the image border has left and ends")
    merge_distance: float = Field(0.1, ge=0.0, le=2.0, description="two targets within this "
                                  "many of their sizes (mean box side) of each other for "
                                  "merge_after frames follow one person: the one with the "
                                  "lower response ends (0: never)")
    merge_after: int = Field(10, ge=1, le=100, description="frames two targets must stay "
                             "within merge_distance; at most neighbourhood.history")


class DetectorConfig(_Model):
    """Births without seeds: people entering at the image border or at entry zones,
    found by their motion (crowdtrack.tracking.entries)."""

    enabled: bool = Field(True, description="detect people entering the image (switch off "
                          "here, or with --no-detect, to track only seeded people)")
    border: float = Field(1.5, ge=0.0, le=20.0, description="width of the entry band along "
                          "the image border, in target sizes (0: no border band)")
    inset: float = Field(0.3, ge=0.0, le=5.0, description="the band starts this far in from "
                         "the border, in target sizes (a centre closer is mostly outside)")
    zones: list[tuple[float, float, float, float]] = Field(
        default_factory=list, max_length=64, description="entry zones inside the image "
        "(doors, stairs) as [x0, y0, x1, y1] px rectangles")
    gap: int = Field(4, ge=1, le=10, description="motion is the change against the frame "
                     "this many frames before")
    min_motion: float = Field(12.0, gt=0.0, le=255.0, description="a person moves when the "
                              "mean absolute change over a target-sized box is at least this "
                              "many grey levels")
    explained: float = Field(0.8, ge=0.0, le=3.0, description="motion within this distance "
                             "of a tracked target (where it is predicted now and where it was "
                             "gap frames before) is its own, in target sizes")
    clear: float = Field(1.0, gt=0.0, le=5.0, description="a motion peak closer than this "
                         "to a live target (or to a stronger peak) is not a new person, in "
                         "target sizes")
    confirm: int = Field(3, ge=1, le=100, description="frames a tentative target must be "
                         "seen (appearance response >= lifecycle.min_score, no other target "
                         "within half a size, not walking out of the border band, centre at "
                         "least inset + 0.5 sizes in) to be active")
    travel: float = Field(0.3, ge=0.0, le=10.0, description="and it must have moved this far "
                          "from where it was born, in target sizes (clutter does not move)")
    window: int = Field(10, ge=1, le=1000, description="a target still tentative this many "
                        "frames after its birth is dropped (it ends)")
    heads: bool | Literal["auto"] = Field(
        "auto", description="place a birth at the head of its motion blob (the top of an "
        "upright person seen at a slant, whose moving body hangs below the tracked head) "
        "instead of at the blob's strongest point; 'auto': where the window anchor is above "
        "0 (appearance.anchor, a camera at a slant tracking heads)")
    body: float = Field(4.0, ge=0.5, le=20.0, description="heads: how far above the "
                        "strongest point of its motion a person's head may be, in target "
                        "sizes (the climb stops where the motion falls to half)")
    first_id: int = Field(1_000_000, ge=0, le=2**62, description="detected targets take ids "
                          "from here up (after the largest id used, if higher); give seeds "
                          "ids below it")


class ComputeConfig(_Model):
    """How the work of a frame uses the machine (no effect on the tracks)."""

    threads: int = Field(0, ge=0, le=256, description="threads for the appearance models' "
                         "batches of targets (FFTs and compiled kernels release the GIL; 0: "
                         "one per core the process may use: its CPU affinity, capped by its "
                         "cgroup's CPU quota rounded up, as in a container with a CPU limit); "
                         "besides them the next frame is decoded and its features computed "
                         "on a thread, and the detector's pixel stage runs on another; OpenCV's "
                         "own pool gets as many; 1: everything on one thread, stage after "
                         "stage")

    def thread_count(self) -> int:
        """The threads :attr:`threads` asks for, 0 resolved to the cores this process may
        use (:func:`crowdtrack.cores.available_cores`)."""
        return self.threads or available_cores()


class PipelineConfig(_Model):
    """The tracker workers' and the merger's waits and bounds (``crowdtrack tracker``,
    ``merger``, ``run``; ``track`` uses ``max_targets``). Every buffer keyed by frame
    holds at most ``frames_ahead`` frames past the last one done; what falls outside,
    what is larger than ``max_message_mb`` and what names a tile outside the grid is
    dropped and counted (docs/LIFECYCLE.md, "Faults")."""

    wait_timeout: float = Field(120.0, gt=0.0, le=86400.0, description="s: a worker gives up "
                                "when the seeds, the merger's state or a hand-off stay "
                                "missing this long; the merger, when a tile has no worker at "
                                "start")
    tile_timeout: float = Field(60.0, gt=0.0, le=86400.0, description="s: the merger merges a "
                                "frame without the tiles that have not answered this long "
                                "after the first did (their targets coast, counted)")
    relearn_wait: float = Field(2.0, gt=0.0, le=600.0, description="s: a worker waits this "
                                "long for the models of targets entering from a dead tile, "
                                "then learns them from its own crop")
    ghost_wait: float = Field(20.0, gt=0.0, le=3600.0, description="s: a worker waits this "
                              "long for a live neighbour tile's ghosts (the candidates of its "
                              "targets in this tile's region), then solves with those "
                              "targets fixed at their predictions (counted)")
    respond_ahead: bool = Field(False, description="while the merger's state is on its "
                                "way, a worker responds on the next crop for its own targets, "
                                "guessing the state keeps its answers; the search takes only "
                                "what the state bears out, bit for bit (docs/PIPELINE.md, 'One "
                                "frame'). Off: on emulated hosts under a CPU quota the guess "
                                "costs more than it saves (docs/PIPELINE.md, 'Session 16')")
    checkpoint_every: int = Field(10, ge=1, le=100_000, description="frames: each tile's "
                                  "region's models go to the merger this often (what a "
                                  "worker taking the tile over starts from)")
    move_timeout: float = Field(30.0, gt=0.0, le=3600.0, description="s: a tile moving to "
                                "another worker (rebalancing) whose new worker is not ready "
                                "this long stays where it is")
    frames_ahead: int = Field(500, ge=8, le=1_000_000, description="frames past the last one "
                              "done that a worker's crops, the merger's answers and births "
                              "may be for; farther ones are dropped and counted (20 s at 25 "
                              "frames/s)")
    crops_ahead: int = Field(32, ge=2, le=10_000, description="frames of crops a worker "
                             "holds past the last one it tracked (ingest's credit window is "
                             "4); crops of later frames are dropped and counted")
    max_message_mb: float = Field(256.0, gt=0.0, le=16384.0, description="MB: larger "
                                  "messages are dropped and counted before they are decoded "
                                  "(a raw 4K frame is 25 MB)")
    max_targets: int = Field(20_000, ge=1, le=10_000_000, description="people a stream may "
                             "track at once: more seeds are refused up front, and births past "
                             "it are dropped and counted (each costs ~50 kB of models and "
                             "state)")


_NAME = r"^[A-Za-z0-9_.-]{1,64}$"


class ZoneConfig(_Model):
    """A counting zone: a polygon on the image (or on the ground, ``counting.units``)."""

    name: str = Field(pattern=_NAME, description="the zone's name in counts and CSVs "
                      "(letters, digits, _ . -)")
    polygon: list[tuple[float, float]] = Field(min_length=3, max_length=256,
                                               description="corners [x, y], in order")
    alarm: float | None = Field(None, gt=0.0, le=100.0, description="density alarm for this "
                                "zone, people/m2 (default: counting.alarm)")


class LineConfig(_Model):
    """A counting line: people crossing the segment a-b, by direction."""

    name: str = Field(pattern=_NAME, description="the line's name in counts and CSVs")
    a: tuple[float, float] = Field(description="one end [x, y]")
    b: tuple[float, float] = Field(description="the other end [x, y]; 'forward' is crossing "
                                   "from the left of a->b to its right, as seen on the image")


class CountingConfig(_Model):
    """Counts over the tracks (crowdtrack.analytics.counting): people per zone, dwell
    time, density, crossings per line and direction. Active and lost targets count;
    tentative ones (not confirmed yet) do not."""

    zones: list[ZoneConfig] = Field(default_factory=list, max_length=64,
                                    description="counting zones")
    lines: list[LineConfig] = Field(default_factory=list, max_length=64,
                                    description="counting lines")
    homography: Path | None = Field(None, description="a 3x3 homography from image px to "
                                    "ground metres: a JSON file, {\"homog\": [[...], [...], "
                                    "[...]]} (grand-central's H.json) or a bare 3x3 list; "
                                    "densities in people/m2 need it")
    units: Literal["px", "m"] = Field("px", description="the units of the zones' and lines' "
                                      "coordinates: image px, or ground metres (mapped into "
                                      "the image by the homography)")
    alarm: float = Field(0.0, ge=0.0, le=100.0, description="a zone whose density is above "
                         "this many people/m2 is in alarm (0: no alarm)")

    @model_validator(mode="after")
    def _consistent(self) -> CountingConfig:
        names = [z.name for z in self.zones] + [ln.name for ln in self.lines]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"counting: the name {dup[0]!r} is used twice (zones and lines "
                             "need names of their own)")
        if self.units == "m" and self.homography is None:
            raise ValueError("counting.units = 'm' needs counting.homography (image px to "
                             "metres)")
        if (self.alarm or any(z.alarm for z in self.zones)) and self.homography is None:
            raise ValueError("a density alarm (people/m2) needs counting.homography")
        for ln in self.lines:
            if ln.a == ln.b:
                raise ValueError(f"counting line {ln.name!r}: its ends are the same point")
        return self

    @property
    def enabled(self) -> bool:
        """Anything to count."""
        return bool(self.zones or self.lines)


class TrackerConfig(_Model):
    """Everything the tracker needs; TOML sections are the field names."""

    appearance: AppearanceConfig = Field(default_factory=AppearanceConfig,
                                         description="appearance term")
    candidates: CandidateConfig = Field(default_factory=CandidateConfig,
                                        description="candidate locations")
    motion: MotionConfig = Field(default_factory=MotionConfig, description="motion term")
    neighbourhood: NeighbourhoodConfig = Field(default_factory=NeighbourhoodConfig,
                                               description="neighbourhood-motion term")
    proximity: ProximityConfig = Field(default_factory=ProximityConfig,
                                       description="spatial-proximity term")
    group: GroupConfig = Field(default_factory=GroupConfig, description="group term")
    solver: SolverConfig = Field(default_factory=SolverConfig, description="BQP solver")
    lifecycle: LifecycleConfig = Field(default_factory=LifecycleConfig,
                                       description="lost and ended targets")
    detector: DetectorConfig = Field(default_factory=DetectorConfig,
                                     description="births of people entering the image")
    compute: ComputeConfig = Field(default_factory=ComputeConfig,
                                   description="threads (speed only, same tracks)")
    pipeline: PipelineConfig = Field(default_factory=PipelineConfig,
                                     description="the workers' and merger's waits and bounds")
    counting: CountingConfig = Field(default_factory=CountingConfig,
                                     description="counting zones and lines over the tracks")

    @model_validator(mode="after")
    def _merge_within_history(self) -> TrackerConfig:
        if self.lifecycle.merge_after > self.neighbourhood.history:
            raise ValueError(
                f"lifecycle.merge_after ({self.lifecycle.merge_after}) is longer than the "
                f"track history kept, neighbourhood.history ({self.neighbourhood.history}): "
                "lower the first or raise the second")
        return self

    def with_terms(self, terms: set[str]) -> TrackerConfig:
        """A copy with exactly ``terms`` (names of :data:`TERMS`) switched on; the
        appearance term is always on (it is what the tracker sees)."""
        unknown = terms - set(TERMS)
        if unknown:
            raise InputError(
                f"--terms: unknown term{'s' if len(unknown) > 1 else ''} "
                f"{', '.join(sorted(unknown))}; choose from {', '.join(TERMS)}"
            )
        update = {
            name: getattr(self, name).model_copy(update={"enabled": name in terms})
            for name in TERMS[1:]
        }
        return self.model_copy(update=update)

    def to_toml(self) -> str:
        """The configuration as TOML, every field with its description as a comment."""
        lines = []
        for section, field in type(self).model_fields.items():
            sub = getattr(self, section)
            lines.append(f"[{section}]  # {field.description}")
            for name, f in type(sub).model_fields.items():
                v = getattr(sub, name)
                if v is None:  # TOML has no null: unset, shown as a comment
                    lines.append(f"# {name} =  # {f.description} (unset)")
                    continue
                lines.append(f"{name} = {_toml_value(v)}  # {f.description}")
            lines.append("")
        return "\n".join(lines)


def _toml_value(v) -> str:
    """``v`` as a TOML value (inline tables for models, their unset fields left out)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str | Path):
        return json.dumps(str(v))
    if isinstance(v, BaseModel):
        items = [f"{k} = {_toml_value(x)}" for k, x in v if x is not None]
        return "{" + ", ".join(items) + "}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def load_config(path: str | Path | None, *, no_detect: bool = False) -> TrackerConfig:
    """Read a TOML configuration (None: the defaults); InputError names the bad key.
    ``no_detect``: the detector of people entering switched off (``--no-detect``)."""
    config = load_model(TrackerConfig, path)
    if no_detect:
        config = config.model_copy(update={
            "detector": config.detector.model_copy(update={"enabled": False})})
    return config
