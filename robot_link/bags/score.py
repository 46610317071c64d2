"""Scoring a bag: its trials' objective metrics (nav_core.metrics) and what each trial's data held.

The metrics are computed as the console computes a live trial's (app.lab.service's
``compute_metrics`` on the series): the robot from odometry, the pedestrians as tracked,
the walls as mapped at the trial's start, the start->goal axis from the robot's first pose
to ``goal`` (default: where the robot is at the trial's end, as a bag does not say where
the goal was). The report per trial counts messages per topic, the longest gap and the
gaps over 2.5 median periods, malformed and unplaced messages, and the pedestrian's track
coverage (share of samples with the main track, column 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nav_core.metrics import trial_metrics
from robot_link.bags.reader import BagMessages, Topic, read_bag, wanted_topics
from robot_link.bags.replay import Diagnostics, Samples, replay
from robot_link.bags.split import Window, select, windows
from robot_link.config import LinkConfig


@dataclass(frozen=True)
class TopicReport:
    messages: int
    max_gap: float  # [s], inf with fewer than two messages
    gaps: int  # intervals longer than 2.5 median periods
    malformed: int
    unplaced: int


@dataclass(frozen=True)
class ScoredTrial:
    """One trial of a bag: its window, metrics (``TrialMetrics.as_dict()``, or ``None`` with
    ``error`` saying why), ``encounter`` (a pedestrian was ever tracked), track coverage
    (share of samples with the main track / with any), and the per-topic report."""

    bag: str
    sha256: str
    window: Window
    metrics: dict[str, Any] | None
    error: str
    encounter: bool
    coverage: float
    coverage_any: float
    topics: dict[str, TopicReport] = field(default_factory=dict)
    samples: int = 0


@dataclass(frozen=True)
class BagScore:
    path: str
    sha256: str
    start_ns: int  # log time of the bag's first message [ns since the epoch]
    truncated: str
    missing: tuple[str, ...]
    trials: list[ScoredTrial]
    replayed: Samples | None = field(default=None, repr=False, compare=False)  # every sample, for import


def _topic_report(times: list[float], w: Window, diag: Diagnostics, name: str) -> TopicReport:
    t = np.asarray([x for x in times if w.start - 1e-9 <= x <= w.end + 1e-9])
    dt = np.diff(t)
    med = float(np.median(dt)) if dt.size else float("inf")
    return TopicReport(messages=int(t.size), max_gap=float(dt.max()) if dt.size else float("inf"),
                       gaps=int((dt > 2.5 * med).sum()) if dt.size else 0,
                       malformed=int(diag.rejected.get(name, 0)), unplaced=int(diag.unplaced.get(name, 0)))


def score_window(s: Samples, w: Window, diag: Diagnostics, bag: BagMessages,
                 goal: tuple[float, float] | None = None) -> ScoredTrial:
    idx = select(s.t, w)
    topics = {name: _topic_report(times, w, diag, name) for name, times in diag.times.items()}
    common = dict(bag=str(bag.path), sha256=bag.sha256, window=w, topics=topics, samples=int(idx.size))
    if idx.size < 2:
        return ScoredTrial(metrics=None, error="fewer than 2 odometry samples in the window",
                           encounter=False, coverage=0.0, coverage_any=0.0, **common)
    xy, vel = s.ped_xy[idx], s.ped_vel[idx]
    seen = np.isfinite(xy).all(axis=-1)
    coverage, coverage_any = float(seen[:, 0].mean()), float(seen.any(axis=1).mean())
    if not seen.any():
        return ScoredTrial(metrics=None, error="no pedestrian tracked in the window (no encounter)",
                           encounter=False, coverage=coverage, coverage_any=coverage_any, **common)
    robot = s.robot[idx]
    end = robot[-1, :2] if goal is None else np.asarray(goal, float)
    walls = s.walls[idx[0]]
    try:
        m = trial_metrics(s.t[idx] - s.t[idx[0]], robot[:, :2], robot[:, 2], robot[:, 3], xy, vel,
                          start=robot[0, :2], goal=end, walls=walls if walls.size else None)
    except ValueError as exc:
        return ScoredTrial(metrics=None, error=str(exc), encounter=True, coverage=coverage,
                           coverage_any=coverage_any, **common)
    return ScoredTrial(metrics=m.as_dict(), error="", encounter=True, coverage=coverage,
                       coverage_any=coverage_any, **common)


def score_bag(path: str | Path, cfg: LinkConfig, *, explicit: list[tuple[float, float]] | None = None,
              markers: str | None = None, tracks: str | None = None,
              goal: tuple[float, float] | None = None) -> BagScore:
    """Read, replay, split and score one bag (BagError with one line on a bad file)."""
    topics: list[Topic] = wanted_topics(cfg, markers=markers, tracks=tracks, lidar=not tracks)
    bag = read_bag(path, topics)
    samples, diag = replay(bag, cfg)
    found = windows(bag, explicit=explicit, markers=bool(markers))
    trials = [score_window(samples, w, diag, bag, goal) for w in found]
    return BagScore(str(bag.path), bag.sha256, bag.start_ns, bag.truncated, bag.missing, trials, samples)
