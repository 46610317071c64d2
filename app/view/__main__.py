"""``python -m app.view``: the live view alone, driven by a simulated passing trial (app/view/demo.py)."""

from app.view.demo import main

raise SystemExit(main())
