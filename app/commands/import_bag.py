"""``pedsafe import-bag BAG... --data DIR --participant CODE``: recorded trials into a study.

The bags are scored as ``pedsafe score`` scores them (same options), and each trial with
an encounter fills the participant's next scheduled trial (of ``--variant`` if given) as a
real trial, ``end_reason`` "imported", with the bag's name and SHA-256 in the audit log
(app.lab.bag_import). ``--ratings FILE``: the participant's four ratings per trial.
"""

from __future__ import annotations

from pathlib import Path

from app.commands.common import variant_arg
from app.commands.export import open_existing_store


def add_parser(sub) -> None:
    p = sub.add_parser("import-bag", help="score ROS 2 bags and add their trials to a study",
                       description=__doc__.splitlines()[0])
    p.add_argument("bags", nargs="+", type=Path, metavar="BAG")
    p.add_argument("--data", type=Path, required=True, metavar="DIR", help="the study's data directory")
    p.add_argument("--participant", required=True, metavar="CODE", help="a participant registered in the study")
    p.add_argument("--variant", type=variant_arg, help="the navigator the trials ran (default: the schedule's)")
    p.add_argument("--ratings", type=Path, metavar="FILE",
                   help="CSV with comfort, smoothness, distance, speed (1-5), one row per trial")
    p.add_argument("--config", type=Path, metavar="FILE", help="robot.toml naming the bag's topics")
    p.add_argument("--markers", metavar="TOPIC")
    p.add_argument("--window", action="append", metavar="START:END")
    p.add_argument("--tracks", metavar="TOPIC")
    p.add_argument("--goal", metavar="X,Y")
    p.set_defaults(run=run)


def run(args) -> int:
    from app.commands.score import score_args
    from app.lab.bag_import import import_scores, read_ratings
    from app.study.protocol import ProtocolError

    ratings = read_ratings(args.ratings) if args.ratings is not None else None
    store = open_existing_store(args.data)
    try:
        scores = score_args(args)
        for s in scores:
            if s.truncated:
                print(f"{s.path}: {s.truncated}; scored up to there")
        try:
            done = import_scores(store, scores, args.participant, args.variant.value if args.variant else None,
                                 ratings)
        except ProtocolError as exc:
            raise ValueError(str(exc)) from None
    finally:
        store.close()
    for t in done:
        m = t.metrics
        assert m is not None  # import_scores takes only the scored trials with an encounter
        print(f"imported trial {t.k} of {t.n} of {t.participant_code} "
              f"({t.variant}, {t.state}): D_min {m['D_min']:.2f} m, T_p {m['T_p']:.2f} s")
    return 0
