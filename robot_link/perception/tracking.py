"""Multi-person tracking: one constant-velocity Kalman filter per person, in the world frame.

State per track: (x, y, vx, vy) in the world (odom) frame. Detections are transformed to
that frame with the robot pose at their sample time before they reach the tracker, so the
filter sees people move and not the robot: the velocities it estimates are over ground,
with the robot's own translation and rotation removed.

All tracks share one state time; predict and update are vectorized over tracks (and over
the assigned pairs). Association: a gated assignment (Hungarian, scipy) on the negative
log-likelihood d² + ln|S| of each detection under each track's predicted position, first
to confirmed tracks, then the leftovers to tentative ones, so a fresh duplicate cannot
steal a confirmed person's detection. A tentative track becomes confirmed - and gets its
public integer id, never reused - after ``n_birth`` detections; any track dies when
it has gone without a detection for its time-out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


@dataclass(frozen=True)
class TrackerParams:
    """Kalman-filter and track-management constants (SI units).

    ``accel_psd`` q [m²/s³] white-acceleration spectral density of the CV model (walking
    people change velocity by ~0.5-1 m/s within ~1 s; larger q tracks turns with less lag
    but noisier velocities); ``meas_std`` [m] default detection
    position std; ``init_speed_std`` [m/s] prior std of a new track's velocity;
    ``gate_chi2`` squared Mahalanobis gate (13.8 = 99.9 % of χ²(2)) and ``gate_distance``
    [m] a hard Euclidean cap on it; ``n_birth`` detections to confirm a track;
    ``t_death`` [s] / ``t_tentative`` [s] time without a detection after which a confirmed /
    tentative track is dropped (0.25 s forgives one missed 10 Hz frame; longer lets random
    clutter confirm more often); ``birth_exclusion`` [m] no track is born this close to an
    existing one (a late duplicate of a person already tracked); ``max_lag`` [s] how far
    behind the tracker's time a detection may arrive and still be used.
    """

    accel_psd: float = 0.5
    meas_std: float = 0.10
    init_speed_std: float = 1.0
    gate_chi2: float = 13.8
    gate_distance: float = 1.0
    n_birth: int = 3
    t_death: float = 1.0
    t_tentative: float = 0.25
    birth_exclusion: float = 0.35
    max_lag: float = 0.25

    def __post_init__(self) -> None:
        for field in ("accel_psd", "meas_std", "init_speed_std", "gate_chi2", "gate_distance",
                      "t_death", "t_tentative", "birth_exclusion", "max_lag"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise ValueError(f"{field}: expected a finite number >= 0, got {value!r}")
        for field in ("accel_psd", "meas_std", "init_speed_std", "gate_chi2", "gate_distance",
                      "t_death", "t_tentative"):
            if getattr(self, field) <= 0:
                raise ValueError(f"{field}: must be > 0, got {getattr(self, field)!r}")
        if isinstance(self.n_birth, bool) or not isinstance(self.n_birth, int) or self.n_birth < 1:
            raise ValueError(f"n_birth: expected an integer >= 1, got {self.n_birth!r}")


def cv_transition(dt: float) -> np.ndarray:
    """(4, 4) constant-velocity transition for state (x, y, vx, vy) over ``dt`` [s]."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    return f


def cv_process_noise(dt: float, q: float) -> np.ndarray:
    """(4, 4) discretized white-acceleration noise, PSD ``q``, over |dt|."""
    a = abs(dt)
    out = np.zeros((4, 4))
    out[0, 0] = out[1, 1] = q * a ** 3 / 3.0
    out[0, 2] = out[2, 0] = out[1, 3] = out[3, 1] = q * a ** 2 / 2.0
    out[2, 2] = out[3, 3] = q * a
    return out


def _predict(x, p, dt: float, q: float):
    if not len(x):  # no tracks: nothing to move (the common case far from anyone)
        return x, p
    f = cv_transition(dt)
    return x @ f.T, f @ p @ f.T + cv_process_noise(dt, q)


def _innovation(x, p, z, r2):
    """Pairwise innovation (M, N, 2), its covariance's inverse (M, N, 2, 2) and ln det."""
    nu = z[:, None, :] - x[None, :, :2]
    a = p[None, :, 0, 0] + r2[:, None]
    b = np.broadcast_to(p[None, :, 0, 1], a.shape)
    d = p[None, :, 1, 1] + r2[:, None]
    det = a * d - b * b
    inv = np.stack([np.stack([d, -b], -1), np.stack([-b, a], -1)], -2) / det[..., None, None]
    return nu, inv, np.log(det)


class Tracker:
    """Constant-velocity multi-person tracker in the world frame (see module docstring).

    ``update(det_xy, stamp, std=None)`` ingests one frame of detections (M, 2) [m] taken at
    ``stamp`` [s]; ``tracks(now)`` returns the confirmed tracks predicted to ``now``.
    """

    def __init__(self, params: TrackerParams = TrackerParams()) -> None:
        self.params = params
        self._t: float | None = None
        self._x = np.zeros((0, 4))
        self._p = np.zeros((0, 4, 4))
        self._last = np.zeros(0)
        self._hits = np.zeros(0, dtype=int)
        self._id = np.zeros(0, dtype=int)  # 0 while tentative
        self._next_id = 1
        self.stamp: float | None = None  # newest detection time ingested [s]
        self.dropped_stale = 0

    def __len__(self) -> int:
        return len(self._x)

    def update(self, det_xy, stamp: float, std=None) -> np.ndarray:
        """Ingest detections (M, 2) world [m] sampled at ``stamp`` [s]; ``std`` (M,) or scalar
        position std [m] (default ``params.meas_std``). Returns (M,) the public id each
        detection went to (0: a tentative track or none; -1: dropped as too old)."""
        par = self.params
        z = np.asarray(det_xy, dtype=float)
        if z.size == 0:
            z = z.reshape(0, 2)
        if z.ndim != 2 or z.shape[1] != 2:
            raise ValueError(f"det_xy: expected shape (M, 2), got {z.shape}")
        if not np.isfinite(z).all():
            raise ValueError("det_xy: must be finite")
        if isinstance(stamp, bool) or not math.isfinite(float(stamp)):
            raise ValueError(f"stamp: expected a finite time, got {stamp!r}")
        stamp = float(stamp)
        m = len(z)
        sd = np.broadcast_to(np.asarray(par.meas_std if std is None else std, dtype=float), (m,))
        if not (np.isfinite(sd) & (sd > 0)).all():
            raise ValueError("std: must be finite and > 0")
        r2 = sd ** 2
        if self._t is None:
            self._t = stamp
        dt = stamp - self._t
        if dt < -par.max_lag:
            self.dropped_stale += 1
            return np.full(m, -1, dtype=int)
        if dt > 0:
            self._x, self._p = _predict(self._x, self._p, dt, par.accel_psd)
            self._t = stamp
        self.stamp = stamp if self.stamp is None else max(self.stamp, stamp)
        self._prune(self._t)
        # A late detection (dt < 0) is compared with the tracks as they were at its sample
        # time: the mean moves back exactly; no process noise is subtracted (slightly
        # conservative).
        if dt < 0:
            f = cv_transition(dt)
            xm, pm = self._x @ f.T, f @ self._p @ f.T
        else:
            xm, pm = self._x, self._p

        slot = self._associate(xm, pm, z, r2)
        ok = slot >= 0
        det_rows, trk = np.flatnonzero(ok), slot[ok]
        if len(trk):
            xu, pu = self._kalman_update(xm[trk], pm[trk], z[det_rows], r2[det_rows])
            if dt < 0:
                xu, pu = _predict(xu, pu, -dt, par.accel_psd)
            self._x[trk], self._p[trk] = xu, pu
            self._hits[trk] += 1
            self._last[trk] = np.maximum(self._last[trk], stamp)
            fresh = trk[(self._hits[trk] >= par.n_birth) & (self._id[trk] == 0)]
            self._id[fresh] = self._next_id + np.arange(len(fresh))
            self._next_id += len(fresh)
        out = np.zeros(m, dtype=int)
        out[det_rows] = self._id[trk]
        self._birth(z[~ok], r2[~ok], stamp, dt)
        return out

    def tracks(self, now: float, include_tentative: bool = False):
        """Confirmed tracks alive at ``now`` [s], predicted to it.

        Returns ``(ids (N,) int, pos (N, 2) [m], vel (N, 2) [m/s])``, sorted by id
        (tentative tracks, if included, have id 0 and come first).
        """
        if self._t is None or not len(self._x):
            return np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros((0, 2))
        par = self.params
        age = now - self._last
        alive = np.where(self._id > 0, age <= par.t_death, age <= par.t_tentative)
        sel = alive & ((self._id > 0) | include_tentative)
        order = np.flatnonzero(sel)[np.argsort(self._id[sel], kind="stable")]
        x = self._x[order]
        return self._id[order].copy(), x[:, :2] + x[:, 2:] * (now - self._t), x[:, 2:].copy()

    def covariances(self, now: float) -> np.ndarray:
        """(N, 4, 4) state covariances of the tracks ``tracks(now)`` returns, predicted to now."""
        ids, _, _ = self.tracks(now)
        rows = np.flatnonzero(np.isin(self._id, ids) & (self._id > 0))
        rows = rows[np.argsort(self._id[rows])]
        return _predict(self._x[rows], self._p[rows], now - (self._t or now),
                        self.params.accel_psd)[1]

    # -- internals ---------------------------------------------------------------

    def _prune(self, t: float) -> None:
        par = self.params
        age = t - self._last
        keep = np.where(self._id > 0, age <= par.t_death, age <= par.t_tentative)
        if not keep.all():
            self._x, self._p = self._x[keep], self._p[keep]
            self._last, self._hits, self._id = self._last[keep], self._hits[keep], self._id[keep]

    def _associate(self, xm, pm, z, r2) -> np.ndarray:
        """(M,) track row of each detection or -1: confirmed tracks first, then tentative."""
        par = self.params
        slot = np.full(len(z), -1, dtype=int)
        if not len(z) or not len(xm):
            return slot
        nu, s_inv, logdet = _innovation(xm, pm, z, r2)
        d2 = np.einsum("mni,mnij,mnj->mn", nu, s_inv, nu)
        gated = (d2 <= par.gate_chi2) & (np.linalg.norm(nu, axis=2) <= par.gate_distance)
        cost = d2 + logdet
        for stage in (self._id > 0, self._id == 0):
            rows, cols = np.flatnonzero(slot < 0), np.flatnonzero(stage)
            if not len(rows) or not len(cols):
                continue
            sub_gate = gated[np.ix_(rows, cols)]
            sub = np.where(sub_gate, cost[np.ix_(rows, cols)], 1e9)
            r, c = linear_sum_assignment(sub)
            good = sub_gate[r, c]
            slot[rows[r[good]]] = cols[c[good]]
        return slot

    @staticmethod
    def _kalman_update(x, p, z, r2):
        """Vectorized update of K tracks with one position detection each (Joseph form)."""
        s = p[:, :2, :2] + r2[:, None, None] * np.eye(2)
        gain = np.linalg.solve(s, p[:, :2, :]).transpose(0, 2, 1)  # (K, 4, 2) = P Hᵀ S⁻¹
        x = x + np.einsum("kij,kj->ki", gain, z - x[:, :2])
        a = np.eye(4) - np.concatenate([gain, np.zeros_like(gain)], axis=2)  # I - K H
        p = a @ p @ a.transpose(0, 2, 1) + r2[:, None, None] * (gain @ gain.transpose(0, 2, 1))
        return x, 0.5 * (p + p.transpose(0, 2, 1))

    def _birth(self, z, r2, stamp: float, dt: float) -> None:
        par = self.params
        if not len(z):
            return
        keep = np.ones(len(z), dtype=bool)
        if len(self._x):
            f = cv_transition(min(dt, 0.0))
            near = np.linalg.norm(z[:, None, :] - (self._x @ f.T)[None, :, :2], axis=2)
            keep &= (near > par.birth_exclusion).all(axis=1)
        # Among themselves, a detection within the exclusion of an earlier one is a duplicate.
        pair = np.linalg.norm(z[:, None, :] - z[None, :, :], axis=2) <= par.birth_exclusion
        keep &= ~np.triu(pair, k=1).T.any(axis=1)
        z, r2 = z[keep], r2[keep]
        n = len(z)
        x = np.concatenate([z, np.zeros((n, 2))], axis=1)
        p = np.zeros((n, 4, 4))
        p[:, 0, 0] = p[:, 1, 1] = r2
        p[:, 2, 2] = p[:, 3, 3] = par.init_speed_std ** 2
        if dt < 0:
            x, p = _predict(x, p, -dt, par.accel_psd)
        self._x = np.concatenate([self._x, x])
        self._p = np.concatenate([self._p, p])
        self._last = np.concatenate([self._last, np.full(n, stamp)])
        self._hits = np.concatenate([self._hits, np.ones(n, dtype=int)])
        self._id = np.concatenate([self._id, np.zeros(n, dtype=int)])
        if par.n_birth == 1 and n:
            self._id[len(self._id) - n:] = self._next_id + np.arange(n)
            self._next_id += n
