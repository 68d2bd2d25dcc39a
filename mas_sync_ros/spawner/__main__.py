"""``python -m mas_sync_ros.spawner``: the spawner's command line (spawner/cli.py)."""

import sys

from .cli import main

# The usage and the errors name the command as it was typed, not __main__.py.
sys.argv[0] = 'python -m mas_sync_ros.spawner'
sys.exit(main())
