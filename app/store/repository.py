"""Durable study storage: the repository (``Store``) over the tables of app/store/models.py.

Default: SQLite in ``<data>/pedsafe.db`` with WAL and ``synchronous=FULL``, so a
commit is on disk before the HTTP response that confirms it; ``DATABASE_URL``
may point at PostgreSQL instead. Each trial's 50 Hz time series is a file beside
the database (see app/store/series.py); the row keeps its path.

Trials and participants come out as frozen records (app/store/rows.py), the study and
the audit log as plain dicts: never ORM objects, so nothing outside this module holds a
session. Write transactions are serialised by one lock: SQLite
allows a single writer, and a deferred transaction that reads then writes could
otherwise fail with SQLITE_BUSY instead of waiting. On PostgreSQL, which other
processes may share (a second server, ``pedsafe demo``), each write transaction
and the schema set-up also take one transaction-scoped advisory lock, so writers
queue across processes as they do on the SQLite file: each then reads what the
previous one committed (no lost transitions, no duplicate participant index, and a
duplicate code is the same ProtocolError rather than a unique-index violation).
"""

from __future__ import annotations

import os
import secrets
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import create_engine, event, func, make_url, select
from sqlalchemy.exc import DatabaseError, IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.store import data_dir as study_files
from app.store.models import RATING_ITEMS, AuthToken, Base, Event, Meta, Participant, Rating, Study, Trial
from app.store.rows import ParticipantRow, TrialRow
from app.study.protocol import (
    ACTIVE_STATES,
    REPLACED_STATES,
    EndReason,
    InvalidInput,
    ProtocolError,
    TrialState,
    assign_codes,
    counter,
    schedule_for,
    transition,
)
from app.study.settings import decode_numbers, default_settings, encode_numbers, validate_settings


class NotFound(Exception):
    """Unknown id (HTTP 404)."""


class StoreUnreadable(ValueError):
    """The database cannot be opened (corrupted, not a database, unreachable): one line, exit 2."""


# pg_advisory_xact_lock key (bigint) of the study's writers; advisory locks are per database.
_PG_WRITER_LOCK = 0x7065647361666501  # "pedsafe" + 1


def _sqlite_pragmas(dbapi_conn, _record) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=FULL")  # a confirmed commit survives power loss
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=10000")
    cur.close()


class Store:
    """The study database. ``Store.open(data_dir)`` creates it on first use."""

    def __init__(self, url: str, data_dir: Path) -> None:
        self.url = url
        self.data_dir = Path(data_dir)
        self.series_dir = self.data_dir / "trials"
        self.series_dir.mkdir(parents=True, exist_ok=True)
        self.engine = create_engine(url)
        self._pg = self.engine.dialect.name == "postgresql"
        if self.engine.dialect.name == "sqlite":
            event.listen(self.engine, "connect", _sqlite_pragmas)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._write_lock = threading.RLock()
        try:
            self._set_up()
        except BaseException:
            self.engine.dispose()  # a refused or unreadable database stays closed
            raise

    def _set_up(self) -> None:
        if self._pg:  # transactional DDL: a second server starting at once waits, then finds the tables
            with self.engine.begin() as conn:
                conn.execute(select(func.pg_advisory_xact_lock(_PG_WRITER_LOCK)))
                Base.metadata.create_all(conn)
        else:
            Base.metadata.create_all(self.engine)
        with self.write() as s:
            # Checked before anything is written, in the transaction that creates the study: a
            # refused start leaves the database as it was (still fresh, still refused).
            fresh = s.scalar(select(func.count()).select_from(Study)) == 0
            uid_row = s.get(Meta, "study_uid")
            uid = None if uid_row is None else (uid_row.value or {}).get("v")
            recorded = s.scalar(select(func.count()).select_from(Trial)
                                .where(Trial.series_path.is_not(None))) or 0
            study_files.check(self.data_dir, self.engine.url.render_as_string(hide_password=True),
                              fresh=fresh, uid=uid, recorded=recorded)
            if fresh:
                st = default_settings()
                s.add(Study(id=1, created_at=time.time(), settings=st, codes=assign_codes(st["variants"])))
            if uid is None:
                # A study made before study ids keeps its files' plain names (<trial>.npz).
                uid = study_files.new_study_uid()
                s.add(Meta(key="study_uid", value={"v": uid}))
                s.add(Meta(key="file_prefix", value={"v": f"{uid}-" if fresh else ""}))
        self.study_uid: str = uid
        self.file_prefix: str = self.get_meta("file_prefix", "")
        if study_files.read_marker(self.data_dir) is None:
            study_files.write_marker(self.data_dir, uid)

    @classmethod
    def open(cls, data_dir: str | os.PathLike, url: str | None = None) -> Store:
        data_dir = Path(data_dir)
        data_dir.mkdir(parents=True, exist_ok=True)
        url = url or os.environ.get("DATABASE_URL") or f"sqlite:///{data_dir / 'pedsafe.db'}"
        try:
            return cls(url, data_dir)
        except DatabaseError as exc:
            shown = make_url(url).render_as_string(hide_password=True)
            reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
            raise StoreUnreadable(f"database {shown} cannot be opened ({reason}): restore it from a "
                                  "backup, or start a new study in a new --data folder") from None

    def close(self) -> None:
        self.engine.dispose()

    def file_stem(self, trial_id: int) -> str:
        """The name (without suffix) of trial ``trial_id``'s files: ``<study id>-<trial id>``."""
        return f"{self.file_prefix}{int(trial_id)}"

    @contextmanager
    def read(self) -> Iterator[Session]:
        with self._sessions() as s:
            yield s

    @contextmanager
    def write(self) -> Iterator[Session]:
        """One transaction, committed (durably) on exit, rolled back on error."""
        with self._write_lock, self._sessions() as s, s.begin():
            if self._pg:  # released by the commit/rollback; see the module docstring
                s.execute(select(func.pg_advisory_xact_lock(_PG_WRITER_LOCK)))
            yield s

    # ------------------------------------------------------------------ study
    def study(self) -> dict[str, Any]:
        with self.read() as s:
            st = s.get_one(Study, 1)
            return {"settings": dict(st.settings), "codes": dict(st.codes),
                    "simulated": st.simulated, "frozen": self._frozen(s),
                    "created_at": st.created_at}

    @staticmethod
    def _frozen(s: Session) -> bool:
        return s.scalar(select(func.count()).select_from(Trial).where(Trial.state != "scheduled")) != 0

    def update_study(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Apply setting changes. Once a trial has left ``scheduled``, only ``blinded`` may change."""
        with self.write() as s:
            st = s.get_one(Study, 1)
            current = {"navigators": {}, **st.settings}  # a study stored before navigators existed
            new = {**current, **{k: v for k, v in changes.items() if v is not None}}
            # The kept variants keep their parameters; a partial update merges into a variant's
            # current ones (a value not given keeps its value, not Table I's). Parameters given
            # for a variant the study does not have stay, to be refused by name.
            kept = {v: p for v, p in current["params"].items() if v in new["variants"]}
            given = changes.get("params") or {}
            new["params"] = {**kept, **{v: {**current["params"].get(v, {}), **(p or {})}
                                        for v, p in given.items()}}
            new = validate_settings(new)
            frozen_keys = [k for k in new if k != "blinded" and new[k] != current.get(k)]
            if frozen_keys and self._frozen(s):
                raise ProtocolError(f"study settings are frozen after the first trial "
                                    f"(tried to change {', '.join(sorted(frozen_keys))}); "
                                    "only blinding may change")
            if new["variants"] != current["variants"]:
                st.codes = assign_codes(new["variants"])
            st.settings = new
            if new["variants"] != current["variants"] or new["repeats"] != current["repeats"]:
                self._rebuild_schedules(s, new)
            s.add(Event(at=time.time(), kind="study", detail={"changed": sorted(
                k for k in new if new[k] != current.get(k))}))
        return self.study()

    def _rebuild_schedules(self, s: Session, settings: dict[str, Any]) -> None:
        # Only reachable while no trial has run: every trial is still scheduled.
        for p in s.scalars(select(Participant)):
            for t in s.scalars(select(Trial).where(Trial.participant_id == p.id)):
                s.delete(t)
            s.flush()
            self._add_schedule(s, p, settings)

    def set_simulated(self, simulated: bool) -> None:
        with self.write() as s:
            s.get_one(Study, 1).simulated = simulated

    # ------------------------------------------------------------------ participants
    def add_participant(self, fields: dict[str, Any], simulated: bool = False) -> ParticipantRow:
        if fields.get("consent") is not True:
            raise InvalidInput("consent: the participant's consent must be confirmed")
        with self.write() as s:
            # Case-insensitive: "p01" and "P01" read as the same person on paper and in the log.
            same = s.scalar(select(Participant.code).where(func.lower(Participant.code) == fields["code"].lower()))
            if same is not None:
                raise ProtocolError(f"participant code {fields['code']!r} already exists"
                                    + (f" (as {same!r}; codes are case-insensitive)" if same != fields["code"] else ""))
            index = s.scalar(select(func.count()).select_from(Participant))
            p = Participant(study_id=1, index=index, survey_token=secrets.token_urlsafe(24),
                            seed=secrets.randbelow(2**31), simulated=simulated,
                            created_at=time.time(), **fields)
            s.add(p)
            s.flush()
            self._add_schedule(s, p, s.get_one(Study, 1).settings)
            s.add(Event(at=time.time(), kind="participant", detail={"id": p.id, "code": p.code}))
            pid = p.id
        return self.participant(pid)

    def _add_schedule(self, s: Session, p: Participant, settings: dict[str, Any]) -> None:
        # The Williams rows are public, so they index the variants in the order of their
        # secret letter codes: a schedule shows the letter pattern, never the mapping.
        codes = s.get_one(Study, 1).codes
        variants = sorted(settings["variants"], key=lambda v: codes.get(v, v))
        for planned in schedule_for(p.index, variants, settings["repeats"]):
            s.add(Trial(participant_id=p.id, index=planned.index, round=planned.round,
                        variant=planned.variant, state="scheduled", seed=secrets.randbelow(2**31),
                        created_at=time.time(), simulated=p.simulated))

    @staticmethod
    def _participant_row(p: Participant) -> ParticipantRow:
        return ParticipantRow(id=p.id, index=p.index, code=p.code, age=p.age, gender=p.gender,
                              experience=p.experience, trust=p.trust, consent=bool(p.consent),
                              survey_token=p.survey_token, seed=p.seed, simulated=bool(p.simulated),
                              created_at=p.created_at)

    def participant(self, pid: int) -> ParticipantRow:
        with self.read() as s:
            p = s.get(Participant, pid)
            if p is None:
                raise NotFound(f"participant {pid} not found")
            return self._participant_row(p)

    def participants(self) -> list[ParticipantRow]:
        with self.read() as s:
            return [self._participant_row(p) for p in s.scalars(select(Participant).order_by(Participant.id))]

    def participant_by_token(self, token: str) -> ParticipantRow | None:
        with self.read() as s:
            p = s.scalar(select(Participant).where(Participant.survey_token == token))
            return None if p is None else self._participant_row(p)

    # ------------------------------------------------------------------ trials
    def _trial_rows(self, s: Session, trials: list[Trial]) -> list[TrialRow]:
        if not trials:
            return []
        codes = s.get_one(Study, 1).codes
        pids = sorted({t.participant_id for t in trials})
        pcode = dict(s.execute(select(Participant.id, Participant.code).where(Participant.id.in_(pids))).all())
        siblings: dict[int, list[tuple[int, bool]]] = {}
        for pid, i, replaced_by in s.execute(
                select(Trial.participant_id, Trial.index, Trial.replaced_by)
                .where(Trial.participant_id.in_(pids))).all():
            siblings.setdefault(pid, []).append((i, replaced_by is not None))
        ratings = {r.trial_id: r for r in s.scalars(select(Rating).where(
            Rating.trial_id.in_([t.id for t in trials])))}
        out = []
        for t in trials:
            k, n = counter(siblings[t.participant_id], t.index)
            r = ratings.get(t.id)
            out.append(TrialRow(
                id=t.id, participant_id=t.participant_id, participant_code=pcode[t.participant_id],
                index=t.index, round=t.round, k=k, n=n, variant=t.variant,
                variant_code=codes.get(t.variant, "?"), state=TrialState(t.state), seed=t.seed,
                reason=t.reason, end_reason=None if t.end_reason is None else EndReason(t.end_reason),
                requeued_from=t.requeued_from, replaced_by=t.replaced_by, params=t.params,
                metrics=decode_numbers(t.metrics), metrics_error=t.metrics_error,
                ratings=None if r is None else {i: getattr(r, i) for i in RATING_ITEMS},
                series_path=t.series_path, file_stem=self.file_stem(t.id), created_at=t.created_at,
                armed_at=t.armed_at, started_at=t.started_at, ended_at=t.ended_at,
                simulated=bool(t.simulated)))
        return out

    def _trial_row(self, s: Session, t: Trial) -> TrialRow:
        return self._trial_rows(s, [t])[0]

    def trial(self, tid: int) -> TrialRow:
        with self.read() as s:
            t = s.get(Trial, tid)
            if t is None:
                raise NotFound(f"trial {tid} not found")
            return self._trial_row(s, t)

    def trials(self, participant_id: int | None = None,
               states: tuple[TrialState, ...] | None = None) -> list[TrialRow]:
        with self.read() as s:
            q = select(Trial).order_by(Trial.participant_id, Trial.index)
            if participant_id is not None:
                q = q.where(Trial.participant_id == participant_id)
            if states is not None:
                q = q.where(Trial.state.in_(states))
            return self._trial_rows(s, list(s.scalars(q)))

    def next_trial(self, participant_id: int) -> TrialRow | None:
        """The participant's earliest scheduled trial (the only one that may be armed)."""
        with self.read() as s:
            t = s.scalar(select(Trial).where(Trial.participant_id == participant_id,
                                             Trial.state == "scheduled").order_by(Trial.index))
            return None if t is None else self._trial_row(s, t)

    def transition(self, tid: int, action: str, *, requeue: bool = False,
                   detail: dict[str, Any] | None = None, **fields: Any) -> TrialRow:
        """Move trial ``tid`` by ``action`` (see app.study.protocol), set ``fields``, log it.

        ``requeue`` (forced for abort/interrupt) appends a replacement trial with the
        same variant at the end of the participant's schedule.
        """
        with self.write() as s:
            t = s.get(Trial, tid)
            if t is None:
                raise NotFound(f"trial {tid} not found")
            t.state = transition(t.state, action, tid)
            for k, v in fields.items():
                setattr(t, k, encode_numbers(v) if k == "metrics" else v)
            if requeue or t.state in REPLACED_STATES:
                self._requeue(s, t)
            s.add(Event(at=time.time(), kind=action, trial_id=tid, detail=detail))
        return self.trial(tid)

    def _requeue(self, s: Session, t: Trial) -> None:
        last = s.scalar(select(func.max(Trial.index)).where(Trial.participant_id == t.participant_id))
        new = Trial(participant_id=t.participant_id, index=(last or 0) + 1, round=t.round, variant=t.variant,
                    state="scheduled", seed=secrets.randbelow(2**31), requeued_from=t.id,
                    created_at=time.time(), simulated=t.simulated)
        s.add(new)
        s.flush()
        t.replaced_by = new.id

    def repeat_now(self, tid: int) -> TrialRow:
        """Move the replacement of trial ``tid`` (aborted, interrupted, or invalid and
        re-queued) from the end of the schedule to the front of what is left, so it is the
        participant's next trial and the round keeps its variants together; the trials it
        passes move one place back. Returns the replacement."""
        with self.write() as s:
            t = s.get(Trial, tid)
            if t is None:
                raise NotFound(f"trial {tid} not found")
            r = s.get(Trial, t.replaced_by) if t.replaced_by is not None else None
            if r is None or r.state != "scheduled":
                raise ProtocolError(f"trial {tid} has no scheduled replacement to repeat now")
            target = s.scalar(select(func.min(Trial.index)).where(Trial.participant_id == t.participant_id,
                                                                   Trial.state == "scheduled"))
            if target is None or target == r.index:
                return self._trial_row(s, r)
            passed = list(s.scalars(select(Trial).where(Trial.participant_id == t.participant_id,
                                                        Trial.index >= target, Trial.index < r.index)
                                    .order_by(Trial.index.desc())))
            if any(p.state != "scheduled" for p in passed):  # arming goes in order: cannot happen
                raise ProtocolError(f"trial {tid}: a trial after the next one has already run")
            old = r.index
            r.index = -1 - old  # out of the way of the (participant, index) constraint
            s.flush()
            for p in passed:  # from the back, one at a time: each place is free when taken
                p.index += 1
                s.flush()
            r.index = target
            s.add(Event(at=time.time(), kind="repeat_now", trial_id=r.id,
                        detail={"replaces": tid, "from_index": old, "to_index": target}))
            s.flush()
            return self._trial_row(s, r)

    def import_trials(self, trials: list[dict[str, Any]]) -> list[TrialRow]:
        """Scheduled trials filled from recordings, in one transaction (all or none): each
        item has ``id`` (a scheduled trial), ``metrics``, ``series_path``, ``started_at``,
        ``ended_at``, ``ratings`` (the four items, or None) and ``detail`` (the audit log's:
        the bag's name and hash). The trial ends ``finished`` (``rated`` with ratings) with
        ``end_reason`` ``"imported"``."""
        with self.write() as s:
            for item in trials:
                t = s.get(Trial, item["id"])
                if t is None:
                    raise NotFound(f"trial {item['id']} not found")
                t.state = transition(t.state, "import", t.id)
                t.end_reason, t.metrics = EndReason.IMPORTED, encode_numbers(item["metrics"])
                t.series_path, t.started_at, t.ended_at = item["series_path"], item["started_at"], item["ended_at"]
                t.simulated = False
                s.add(Event(at=time.time(), kind="import", trial_id=t.id, detail=item["detail"]))
                if item.get("ratings") is not None:
                    t.state = transition(t.state, "rate", t.id)
                    s.add(Rating(trial_id=t.id, submitted_at=time.time(), simulated=False,
                                 **{i: int(item["ratings"][i]) for i in RATING_ITEMS}))
                    s.add(Event(at=time.time(), kind="rate", trial_id=t.id, detail={"imported": True}))
        return [self.trial(item["id"]) for item in trials]

    def rate(self, tid: int, ratings: dict[str, int], simulated: bool = False) -> TrialRow:
        """Store the participant's four ratings; the trial must be finished and unrated."""
        with self.write() as s:
            t = s.get(Trial, tid)
            if t is None:
                raise NotFound(f"trial {tid} not found")
            if t.state == "rated":
                raise ProtocolError(f"trial {tid} is already rated (one submission per trial)")
            t.state = transition(t.state, "rate", tid)
            s.add(Rating(trial_id=tid, submitted_at=time.time(), simulated=simulated,
                         **{i: int(ratings[i]) for i in RATING_ITEMS}))
            s.add(Event(at=time.time(), kind="rate", trial_id=tid))
            try:
                s.flush()
            except IntegrityError:
                raise ProtocolError(f"trial {tid} is already rated (one submission per trial)") from None
        return self.trial(tid)

    def recover(self) -> list[int]:
        """After a restart: running trials become ``interrupted`` (re-queued), armed ones scheduled."""
        with self.write() as s:
            hit = []
            for t in s.scalars(select(Trial).where(Trial.state.in_(ACTIVE_STATES))):
                if t.state == "running":
                    t.state = "interrupted"
                    t.reason = "server stopped during the trial"
                    t.ended_at = time.time()
                    self._requeue(s, t)
                    hit.append(t.id)
                else:
                    t.state, t.armed_at = "scheduled", None
                s.add(Event(at=time.time(), kind="recover", trial_id=t.id, detail={"state": t.state}))
        return hit

    def log(self, kind: str, trial_id: int | None = None, detail: dict[str, Any] | None = None) -> None:
        with self.write() as s:
            s.add(Event(at=time.time(), kind=kind, trial_id=trial_id, detail=detail))

    def events(self, trial_id: int | None = None) -> list[dict[str, Any]]:
        with self.read() as s:
            q = select(Event).order_by(Event.id)
            if trial_id is not None:
                q = q.where(Event.trial_id == trial_id)
            return [{"id": e.id, "at": e.at, "kind": e.kind, "trial_id": e.trial_id, "detail": e.detail}
                    for e in s.scalars(q)]

    # ------------------------------------------------------------------ auth tokens, meta
    def add_token(self, token_hash: str, ttl_s: float) -> None:
        now = time.time()
        with self.write() as s:
            for old in s.scalars(select(AuthToken).where(AuthToken.expires_at <= now)):
                s.delete(old)
            s.add(AuthToken(token_hash=token_hash, created_at=now, expires_at=now + ttl_s))

    def token_valid(self, token_hash: str) -> bool:
        with self.read() as s:
            tok = s.get(AuthToken, token_hash)
            return tok is not None and tok.expires_at > time.time()

    def drop_token(self, token_hash: str) -> None:
        with self.write() as s:
            tok = s.get(AuthToken, token_hash)
            if tok is not None:
                s.delete(tok)

    def withdraw(self, pid: int, reason: str) -> dict[str, Any]:
        """Withdraw participant ``pid`` (their wish, with ``reason``): kept, with every trial and
        the audit log entry, but out of the statistics and never armed or surveyed again.
        Kept in the meta table (no schema change for existing data dirs)."""
        p = self.participant(pid)
        withdrawn = dict(self.get_meta("withdrawn", {}))
        if str(pid) in withdrawn:
            raise ProtocolError(f"participant {p.code} has already withdrawn")
        withdrawn[str(pid)] = {"at": time.time(), "reason": reason}
        self.set_meta("withdrawn", withdrawn)
        self.log("withdraw", None, {"id": pid, "code": p.code, "reason": reason})
        return withdrawn[str(pid)]

    def withdrawn(self) -> dict[int, dict[str, Any]]:
        """Withdrawn participants by id: ``{"at": epoch [s], "reason": str}``."""
        return {int(k): v for k, v in (self.get_meta("withdrawn", {}) or {}).items()}

    def get_meta(self, key: str, default: Any = None) -> Any:
        with self.read() as s:
            m = s.get(Meta, key)
            return default if m is None else (m.value or {}).get("v", default)

    def set_meta(self, key: str, value: Any) -> None:
        with self.write() as s:
            m = s.get(Meta, key)
            if m is None:
                s.add(Meta(key=key, value={"v": value}))
            else:
                m.value = {"v": value}
