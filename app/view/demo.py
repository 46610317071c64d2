"""The view without the server: a simulated passing trial and the ``python -m app.view`` runner.

``DemoWorld`` walks the robot and one constant-velocity pedestrian toward each other
in a short hall, one ``nav_core.navigate`` call per ``tick()``, and yields the same
``TickRecord``s the control loop does; ``main`` feeds such trials back to back into a
``ViserView`` (its sliders change the demo navigator). Tests use ``DemoWorld`` as a
tick source too.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from app.control.ticks import TickRecord, TrialInfo
from app.study.protocol import visible_variant
from app.view.viser_view import ViserView
from nav_core.params import Params, Variant, params_for


class DemoWorld:
    """A tiny world for running the view without the server: the robot and one
    constant-velocity pedestrian walking toward each other in a 3.2 m hall
    (the paper's facing trial, shortened). ``tick()`` runs ``nav_core.navigate``."""

    def __init__(self, variant: Variant | str = Variant.PTSFM, params: Params | None = None,
                 *, length: float = 14.0, ped_speed: float = 1.2, ped_y: float = 0.2) -> None:
        from nav_core.scenarios import hall

        self.variant = Variant(variant)
        self.params = params_for(self.variant, params)
        self.walls = hall(-2.0, length + 2.0, 3.2)
        self.goal = np.array([length - 2.0, 0.0])
        self.length, self.ped_speed, self.ped_y = length, ped_speed, ped_y
        self.trial_id = 0
        self.reset()

    def reset(self) -> None:
        from nav_core.state import RobotState

        self.t = 0.0
        self.robot = RobotState(0.0, 0.0, 0.0, 0.0, 0.0)
        self.ped = np.array([[self.length, self.ped_y]])
        self.ped_v = np.array([[-self.ped_speed, 0.0]])

    def set_nav(self, variant: Variant, params: Params) -> bool:
        self.variant, self.params = Variant(variant), params
        return True

    def nav(self) -> tuple[Variant, Params]:
        return self.variant, self.params

    def done(self) -> bool:
        return bool(np.hypot(*(self.goal - self.robot.position)) < 0.5 or self.t > 30.0)

    def tick(self, dt: float = 0.02, mode: str = "trial", trial_id: int | None = None) -> TickRecord:
        from nav_core import navigate
        from nav_core.dynamics import step_pose
        from nav_core.state import RobotState
        from robot_link.base import Health, Observation

        t0 = time.perf_counter()
        r = self.robot
        out = navigate(r, self.ped, self.ped_v, self.walls, self.goal, self.params,
                       self.variant, dt)
        obs = Observation(t=self.t, robot=r, ped_pos=self.ped.copy(), ped_vel=self.ped_v.copy(),
                          ped_ids=np.arange(len(self.ped)), walls=self.walls, goal=self.goal,
                          stamp_odom=self.t, stamp_peds=self.t, stamp_walls=self.t)
        x, y, th = step_pose(r.x, r.y, r.theta, out.v_cmd, out.omega_cmd, dt)
        self.robot = RobotState(x, y, th, out.v_cmd, out.omega_cmd)
        self.ped = self.ped + self.ped_v * dt
        rec = TickRecord(t=self.t, obs=obs, nav=out, v_cmd=out.v_cmd, omega_cmd=out.omega_cmd,
                         mode=mode, health=Health(True, True, False, 0.0, 0.0),
                         compute_s=time.perf_counter() - t0, period_s=dt, trial_id=trial_id)
        self.t += dt
        return rec

    def info(self, blinded: bool = False) -> TrialInfo:
        return TrialInfo(trial_id=self.trial_id, participant_code="DEMO", variant_code="A",
                         variant=visible_variant(self.variant.value, blinded),
                         params=self.params.as_dict(), simulated=True)


def main(argv: list[str] | None = None) -> int:
    """``python -m app.view [--host H] [--port P] [--seconds S]``: the view alone, driven
    by ``DemoWorld`` trials back to back (sliders change the demo navigator)."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m app.view", description=main.__doc__)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8080)
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after S s (0: run forever)")
    ap.add_argument("--variant", default="PTSFM", choices=[v.value for v in Variant])
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    world = DemoWorld(args.variant)
    view = ViserView(args.host, args.port, on_params_change=world.set_nav, nav_source=world.nav,
                     variant=world.variant, params=world.params).start()
    print(f"pedsafe view: {view.url}", flush=True)
    t_end = time.monotonic() + args.seconds if args.seconds > 0 else float("inf")
    try:
        while time.monotonic() < t_end:
            world.trial_id += 1
            world.reset()
            view.on_trial_start(world.info())
            next_t = time.monotonic()
            while not world.done() and time.monotonic() < t_end:
                view.on_tick(world.tick(trial_id=world.trial_id))
                next_t += 0.02
                time.sleep(max(0.0, next_t - time.monotonic()))
            view.on_trial_end(world.info(), "finished", None)
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        view.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
