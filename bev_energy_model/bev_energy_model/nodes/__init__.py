"""The rclpy nodes of bev-energy: thin wrappers around ``bev_energy_model.core``
(``nodes/common.py`` holds their shared plumbing: parameters, QoS; ``nodes/process.py`` the
process life cycle).

When a node executable (``ros2 run bev_energy_model model_node``, a launch file) is still
importing its modules, a Ctrl-C would raise KeyboardInterrupt in the middle of an import (a
traceback, exit 1).  For those executables only, SIGINT and SIGTERM are noted here from the
first import on, and ``process.run_node`` then ends the process cleanly without starting the
node.  (Other importers - tests, ``bev``, the in-process pipeline - keep their handlers.)
"""

import os
import signal
import sys
import threading

NODE_EXECUTABLES = (
    'model_node',
    'cycle_player_node',
    'pack_sim_node',
    'ekf_node',
    'recorder_node',
    'bag_player_node',
)

#: signals that arrived before run_node took over (numbers, in order)
EARLY_SIGNALS = []


def _note_early(signum, frame):
    EARLY_SIGNALS.append(signum)


if (
    os.path.basename(sys.argv[0] if sys.argv else '') in NODE_EXECUTABLES
    and threading.current_thread() is threading.main_thread()
):
    for _sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_sig, _note_early)
