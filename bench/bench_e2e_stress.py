"""Does the end-to-end zenoh trial finish with a CPU hog on both cores (issue 20)?

Runs ``tests/robot_link/test_e2e_zenoh.py``'s first test (``pedsafe emulate`` as the robot,
``pedsafe serve --link zenoh`` running a full trial against it) ``--runs`` times while
``stress-ng --cpu N`` (Debian's stress-ng; N = the number of cores) keeps every core busy at
ordinary priority, once per server robot.toml setting:

* ``niced``: perception's process ordinary and niced (``[perception] priority = 0``), as
  before this setting existed: the hog starves it into a "stale camera" stop;
* ``default``: the packaged robot.toml (perception's process and its pipe threads at
  SCHED_FIFO 20, below the command path's 40);
* ``chrt``: the default, with the whole server under ``chrt -f 10``: every other thread
  (the web server's, the recorder's) real-time too, below perception, so none of them can
  hold the GIL the path's threads wait for while the hog keeps it off the CPU.

The emulator runs at SCHED_FIFO 30 (``chrt -f 30``): it stands for the base, a computer of
its own, and for the cameras' and lidar's drivers, whose scheduling is theirs; what is
measured is the server's side. Real-time priorities need root or CAP_SYS_NICE (the table says when they
were refused). Prints one row per setting: runs finished, the abort reasons of the others.

    python bench/bench_e2e_stress.py [--runs 5] [--settings niced default chrt]
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TEST = "tests/robot_link/test_e2e_zenoh.py::test_trial_over_zenoh_matches_a_simlink_trial_of_the_same_seed"
# perception's priority (None: as packaged), and the server's command line prefix
SETTINGS: dict[str, tuple[int | None, str]] = {"niced": (0, ""), "default": (None, ""), "chrt": (None, "chrt -f 10")}


def run_once(robot_toml: Path | None, server_prefix: str, cores: int) -> tuple[bool, str]:
    """One test run under the hog: (passed, the failure's first assertion line)."""
    hog = subprocess.Popen(["stress-ng", "--cpu", str(cores), "--timeout", "600s", "--quiet"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)  # the hog on every core first
        env = {**os.environ, "PEDSAFE_E2E_EMULATOR_PREFIX": "chrt -f 30", "PYTHONPATH": str(ROOT)}
        if robot_toml is not None:
            env["PEDSAFE_E2E_ROBOT_CONFIG"] = str(robot_toml)
        env["PEDSAFE_E2E_SERVER_PREFIX"] = server_prefix
        out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", TEST], cwd=ROOT,
                             env=env, capture_output=True, text=True, timeout=900)
    finally:
        hog.kill()
        hog.wait()
    if out.returncode == 0:
        return True, ""
    reason = re.search(r"^E\s+(.*)$", out.stdout, re.M)
    return False, (reason.group(1) if reason else out.stdout.strip().splitlines()[-1])[:600]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--settings", nargs="+", choices=tuple(SETTINGS), default=list(SETTINGS))
    args = ap.parse_args()
    if shutil.which("stress-ng") is None:
        print("bench_e2e_stress: needs stress-ng (apt-get install stress-ng)", file=sys.stderr)
        return 2
    cores = os.cpu_count() or 1
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        packaged = (ROOT / "robot_link" / "robot.toml").read_text()
        for name in args.settings:
            robot_toml = None
            priority, prefix = SETTINGS[name]
            if priority is not None:
                robot_toml = Path(tmp) / f"{name}.toml"
                # The packaged file with [perception] priority (its only "priority = 20") replaced.
                robot_toml.write_text(re.sub(r"^priority = 20$", f"priority = {priority}", packaged, flags=re.M))
            results = [run_once(robot_toml, prefix, cores) for _ in range(args.runs)]
            failures = collections.Counter(reason for ok, reason in results if not ok)
            rows.append((name, sum(ok for ok, _ in results), failures))
            print(f"{name}: {rows[-1][1]}/{args.runs} finished", flush=True)
    print(f"\nEnd-to-end zenoh trial with stress-ng --cpu {cores} (every core busy at ordinary priority)")
    print(f"{'setting':<9} {'finished':>9}  failures")
    for name, ok, failures in rows:
        print(f"{name:<9} {ok:>4} / {args.runs:<2}  " +
              ("; ".join(f"{n}x {reason}" for reason, n in failures.items()) or "-"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
