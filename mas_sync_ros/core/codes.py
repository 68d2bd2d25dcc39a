"""
The numbers every part of a run agrees on: exit statuses, id ranges, the seed range.

The spawner decides what a node's exit status means (a refused configuration ends the run,
any other death of a follower is ridden out), so the nodes and the spawner take these from
one place; the command lines and the nodes' parameter ranges likewise.  Imports nothing.
"""

#: The run (or command) did what was asked: complete, not degraded.
EXIT_OK = 0
#: A node the run needs (clock, leader, monitor) died, a node refused its configuration, or
#: the build failed.
EXIT_FAILED = 1
#: Bad command line or scenario: one line on stderr, nothing was started.
EXIT_USAGE = 2
#: The run reached its end but its results are incomplete or suspect (the reasons are
#: printed and in summary.json); ``mas-sync compare``: the runs do not cover the same records.
EXIT_DEGRADED = 3
#: Interrupted by SIGINT / SIGTERM (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130

#: Exit status of a node that refused its parameters, scenario or environment (one FATAL
#: line): the spawner ends the run on it and never restarts such a node.
NODE_EXIT_CONFIG = EXIT_USAGE
#: Exit status of a node whose configuration was right but whose run was refused (its clock
#: refused it, or saw foreign writers on the run's topics).
NODE_EXIT_REFUSED = EXIT_FAILED

#: Seeds a run accepts (the nodes' ``seed`` parameter, ``--seed`` of the command lines):
#: numpy's SeedSequence refuses negative ones.
MAX_SEED = 2 ** 31 - 1
#: Domain ids the project uses (0-100 keeps Fast DDS ports out of the ephemeral range).
DOMAIN_ID_RANGE = (1, 100)
#: Real-time factors a realtime run accepts, [sim seconds per wall second].
REAL_TIME_FACTOR_RANGE = (1e-3, 1e3)
#: The address of every socket of a run that is given no other: loopback only.
LOOPBACK_ADDRESS = '127.0.0.1'

#: Environment of every node process besides DDS and the package: numpy's OpenBLAS with one
#: thread (the nodes multiply 4 x 4 matrices; a second BLAS thread per process cost 0.5 MB
#: resident and one more thread to schedule, 100 processes on 2 cores).  The spawner puts it
#: in the environment of what it starts; a node started by hand sets it for itself where the
#: caller has not (``mas_sync_ros/nodes/__init__.py``, before numpy is imported).
NODE_ENVIRONMENT = {'OPENBLAS_NUM_THREADS': '1'}
