"""Entry point of the perception process: ``python -m robot_link.perception.child R W NICE``.

A module of its own so that the code it runs lives in ``robot_link.perception.process``
under that name (pickled snapshots then name classes the parent can import), not in
``__main__``.
"""

import signal
import sys

# Before the imports (numpy and the pipeline take a while): a Ctrl-C reaches the whole
# process group, and the parent, not the signal, decides when perception stops.
signal.signal(signal.SIGINT, signal.SIG_IGN)

from robot_link.perception.process import child_main  # noqa: E402

if __name__ == "__main__":
    child_main(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]))
